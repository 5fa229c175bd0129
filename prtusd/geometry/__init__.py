"""TODO: prtusd/geometry."""
