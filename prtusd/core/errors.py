"""Errors the command line turns into one line on stderr and an exit code.

:class:`PrtError` is bad input or usage (exit 2): a missing or unparsable
file, a malformed mesh, an unwritable output folder. Library code raises it
with a message that is a complete sentence naming the offending path; the CLI
prints ``prtusd: <message>`` and exits 2 (a traceback only with ``--debug``).
"""

from __future__ import annotations


class PrtError(Exception):
    """Bad input or usage: one clear line, exit code 2."""

    exit_code = 2
