"""TODO: prtusd/shmath."""
