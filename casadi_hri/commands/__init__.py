"""The subcommands of ``casadi-hri`` (one module per group; :mod:`casadi_hri.cli` parses and dispatches).

Each ``cmd_*`` takes the parsed arguments and returns the exit status; heavy imports stay inside the functions, so
that ``casadi-hri --help`` does not import CasADi.
"""

from __future__ import annotations

import re
import sys

# C0 and C1 control characters and DEL: a terminal acts on them (escape sequences, carriage return, bell).
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")


def printable(text: str) -> str:
    """``text`` with every control character written as an escape (``\\x1b``, ``\\n``), for text that comes from a
    file (a scenario description, a name in a result) and is echoed to the terminal."""
    return _CONTROL.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)


def stderr_line(message: str) -> None:
    """Write one progress line on stderr (flushed), for the long studies whose stdout is the result."""
    sys.stderr.write(message + "\n")
    sys.stderr.flush()
