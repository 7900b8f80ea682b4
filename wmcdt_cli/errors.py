"""User-facing failures: one line naming the problem and the fix, exit status 2."""

from __future__ import annotations

import sys
from typing import NoReturn

EXIT_USAGE = 2


class UserError(Exception):
    """A mistake in the user's input or environment that the user can fix."""


def fail(message: str) -> NoReturn:
    """Print ``error: <message>`` on stderr and exit with status 2 (no traceback)."""
    sys.stderr.write(f"error: {message}\n")
    sys.stderr.flush()
    raise SystemExit(EXIT_USAGE)
