"""TODO: prtusd/usd."""
