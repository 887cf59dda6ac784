"""casadi_hri: fast anticipatory motion planning for close-proximity human-robot interaction."""

__version__ = "0.1.0"
