"""scipy.optimize and scipy.integrate, loaded when first called, not when autotune is imported.

``import autotune.tune`` (and the CLI's start-up) need none of them: scipy.optimize is ~70 ms and
scipy.integrate ~100 ms of CPU on a fresh process. These stand-ins have the signatures of the scipy
functions they forward to (same results: they are the scipy functions).
"""

from __future__ import annotations


def brentq(*args, **kwargs):
    from scipy.optimize import brentq as f

    return f(*args, **kwargs)


def minimize_scalar(*args, **kwargs):
    from scipy.optimize import minimize_scalar as f

    return f(*args, **kwargs)


def quad(*args, **kwargs):
    from scipy.integrate import quad as f

    return f(*args, **kwargs)


def integration_warning() -> type:
    """``scipy.integrate.IntegrationWarning`` (the class; imports scipy.integrate)."""
    from scipy.integrate import IntegrationWarning

    return IntegrationWarning


__all__ = ["brentq", "minimize_scalar", "quad", "integration_warning"]
