"""Errors the command line turns into one line on stderr, and the exit codes.

:class:`PrtError` is bad input or usage (exit 2): a missing or unparsable
file, a malformed mesh, an unwritable output folder. Library code raises it
with a message that is a complete sentence naming the offending path; the CLI
prints ``prtusd: <message>`` and exits 2 (a traceback only with ``--debug``).

Exit codes of every ``prtusd`` command (README "Exit codes"):

- :data:`EXIT_OK` 0 — success;
- :data:`EXIT_FAILED` 1 — the command ran and its verdict is "no": ``check``
  found an error, ``diff`` is over its thresholds;
- :data:`EXIT_BAD_INPUT` 2 — bad input or usage (a :class:`PrtError`, or a
  usage error click reports);
- :data:`EXIT_INTERNAL` 3 — a bug: any other exception, one line
  ``prtusd: internal error: …``;
- :data:`EXIT_INTERRUPTED` 130 — Ctrl-C (128 + SIGINT, as shells report it);
- :data:`EXIT_BROKEN_PIPE` 141 — stdout's reader went away
  (``prtusd inspect --json | head``): nothing printed, as for a writer
  killed by SIGPIPE (128 + 13).
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141


class PrtError(Exception):
    """Bad input or usage: one clear line, exit code 2."""

    exit_code = EXIT_BAD_INPUT
