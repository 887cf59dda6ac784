"""The subcommands of ``casadi-hri`` (one module per group; :mod:`casadi_hri.cli` parses and dispatches).

Each ``cmd_*`` takes the parsed arguments and returns the exit status; heavy imports stay inside the functions, so
that ``casadi-hri --help`` does not import CasADi.
"""

from __future__ import annotations

import sys


def stderr_line(message: str) -> None:
    """Write one progress line on stderr (flushed), for the long studies whose stdout is the result."""
    sys.stderr.write(message + "\n")
    sys.stderr.flush()
