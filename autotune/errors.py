"""Exceptions raised by autotune.

Each subclasses a builtin so callers that catch ``ValueError`` keep working,
and each carries a message that names the problem in the user's terms.
"""


class AutotuneError(Exception):
    """Base class of every error autotune raises on purpose."""


class ModelError(AutotuneError, ValueError):
    """A system description is invalid (NaN, negative order, empty denominator...)."""


class ImproperLoopError(ModelError):
    """A loop or closed loop is improper (numerator order above denominator order)."""


class ParseError(ModelError):
    """A transfer-function string could not be read."""


class ProblemFileError(AutotuneError, ValueError):
    """A problem file is invalid; the message names the offending key path."""


class AnalysisError(AutotuneError, ArithmeticError):
    """An analysis cannot give a trustworthy answer for this system."""


class AccuracyWarning(UserWarning):
    """A number is less accurate than its method's target; the message says by how much."""


def finite_real(v, what: str) -> float:
    """``v`` as a float when it is a finite real number (a bool is not), else a :class:`ModelError` naming ``what``."""
    import math
    import numbers

    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
        raise ModelError(f"{what} must be a finite real number, got {v!r}")
    return float(v)
