"""TODO: prtusd/core."""
