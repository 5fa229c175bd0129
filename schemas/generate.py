"""Regenerate generatedSchema.usda and plugInfo.json from schema.usda.

Usage: ``.venv/bin/python schemas/generate.py`` (from the repository root).
The committed files must come from the usd-core pinned in pyproject.toml;
tests/test_schema.py regenerates them and fails when they differ.
"""

from pathlib import Path

from prtusd.usd.schema import generate

if __name__ == "__main__":
    for path in generate(Path(__file__).resolve().parent):
        print(f"wrote {path}")
