"""TODO: prtusd/tools."""
