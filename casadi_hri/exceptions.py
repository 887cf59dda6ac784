"""Errors raised by casadi_hri.

Every user-facing mistake raises a subclass of :class:`CasadiHriError` whose message names the bad value and what
was expected. The CLI prints the message on one line and exits with status 2.
"""


class CasadiHriError(Exception):
    """Base class of every error that casadi_hri raises on purpose."""


class ConfigError(CasadiHriError):
    """A TOML configuration, setting or CLI option is malformed (unknown key, wrong type, out of range)."""


class RobotNotFound(CasadiHriError):
    """An unknown robot name; the message lists the known robots."""


class FrameNotFound(CasadiHriError):
    """An unknown frame name; the message lists the valid frames."""


class UnsupportedJoint(CasadiHriError):
    """A joint type that the symbolic kinematics cannot transcribe; the message names it."""


class DataFileError(CasadiHriError):
    """A data file is missing or malformed; the message names the file, row and joint where known."""


class CovarianceError(DataFileError):
    """A covariance that is not symmetric positive definite, or not finite."""


class ParameterError(CasadiHriError):
    """A value packed into the NLP parameter vector has the wrong shape or is not finite."""


class LimitError(CasadiHriError):
    """A configuration outside the joint limits (names the joint and the limit)."""


class UnreachableGoal(LimitError):
    """A joint target the robot cannot reach: outside its joint limits (names the joint and the limit)."""


class CodegenError(CasadiHriError):
    """Generating, compiling or loading a compiled solver failed (missing compiler, bad flags...)."""


class PredictorError(CasadiHriError):
    """A predictor cannot be built or trained (missing model file, bad training data...)."""
