"""Regenerate generatedSchema.usda and plugInfo.json from schema.usda.

Usage: ``.venv/bin/python schemas/generate.py`` (from the repository root).
Run it with the usd-core named by ``GENERATED_WITH`` in tests/test_schema.py
(and update that constant when you regenerate with another one): the test
regenerates the files and compares them, by content on any usd-core and
byte for byte on that one.
"""

from pathlib import Path

from prtusd.usd.plugin import generate

if __name__ == "__main__":
    for path in generate(Path(__file__).resolve().parent):
        print(f"wrote {path}")
