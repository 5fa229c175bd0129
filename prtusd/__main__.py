"""``python -m prtusd`` runs the command line."""

from .cli import main

main(prog_name="prtusd")
