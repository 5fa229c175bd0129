"""``python -m prtusd`` runs the command line."""

from __future__ import annotations

from prtusd.cli import main

main(prog_name="prtusd")
