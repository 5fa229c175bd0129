"""TODO: prtusd/testing."""
