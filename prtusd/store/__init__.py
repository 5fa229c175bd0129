"""TODO: prtusd/store."""
