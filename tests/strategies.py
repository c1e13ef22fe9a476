"""Reusable hypothesis strategies and random-loop generators for the tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from autotune.models import FractionalTF


def random_integer_loop(rng: np.random.Generator) -> FractionalTF:
    """A random proper integer-order loop, stable or not, with well-scaled coefficients."""
    nden = int(rng.integers(1, 6))
    nnum = int(rng.integers(0, nden + 1))

    def poly(n, integrator=False):
        # roots in the left or right half plane, real or complex pairs
        roots = [0.0] if integrator and n > 0 else []
        while len(roots) < n:
            if n - len(roots) >= 2 and rng.random() < 0.4:
                re, im = rng.uniform(-3, 1), rng.uniform(0.1, 3)
                roots += [complex(re, im), complex(re, -im)]
            else:
                roots.append(rng.uniform(-4, 1.5))
        return np.atleast_1d(np.real(np.poly(roots)))

    num = poly(nnum) * 10 ** rng.uniform(-1, 1.5)
    den = poly(nden, integrator=rng.random() < 0.2)
    return FractionalTF.from_terms(
        [(c, len(num) - 1 - i) for i, c in enumerate(num)],
        [(c, len(den) - 1 - i) for i, c in enumerate(den)],
    )


def commensurate_fo_loop(rng: np.random.Generator, m: int) -> FractionalTF:
    """A random FO loop whose orders are multiples of 1/m: FO-PI on a random FO plant."""
    k = lambda lo, hi: int(rng.integers(lo, hi + 1)) / m
    den_orders = sorted({k(m // 2, 2 * m), k(1, m), 0.0}, reverse=True)
    den = [(float(rng.uniform(0.05, 3.0)), a) for a in den_orders]
    num = [(float(rng.uniform(0.2, 3.0)) * rng.choice([-1, 1]) ** (rng.random() < 0.15), 0.0)]
    lam = k(1, 2 * m - 1)
    kp, ki = rng.uniform(-1.0, 15.0), rng.uniform(-0.5, 15.0)
    plant = FractionalTF.from_terms(num, den)
    ctrl = FractionalTF.from_terms([(kp, lam), (ki, 0.0)], [(1.0, lam)])
    return ctrl.series(plant)


finite_gain = st.floats(min_value=-50, max_value=50, allow_nan=False, allow_infinity=False)
order = st.floats(min_value=0.05, max_value=1.95, allow_nan=False)


# ----- hypothesis strategies of whole loops (tests/properties) ------------------------------------
#
# A LoopCase is a plant (num/den terms, a dead time) and a FO-PI / PI controller. Its repr is
# the code that rebuilds it, so a falsifying example can be pasted into a test.

from dataclasses import dataclass  # noqa: E402

from autotune.models import FOPID, loop as _loop  # noqa: E402

LOOP_KINDS = ("rational", "rational_delay", "high_degree", "fo_commensurate", "fo_noncommensurate",
              "unstable", "integrator")


@dataclass(frozen=True)
class LoopCase:
    kind: str
    num: tuple[tuple[float, float], ...]
    den: tuple[tuple[float, float], ...]
    delay_s: float
    kp: float
    ki: float
    lam: float

    @property
    def plant(self) -> FractionalTF:
        return FractionalTF.from_terms(self.num, self.den, self.delay_s)

    @property
    def controller(self) -> FOPID:
        return FOPID(self.kp, self.ki, self.lam)

    @property
    def loop(self) -> FractionalTF:
        return _loop(self.controller, self.plant)

    @property
    def integer_order(self) -> bool:
        return self.lam == 1.0 and all(float(a).is_integer() for _, a in self.num + self.den)

    def __repr__(self) -> str:
        return (f"LoopCase({self.kind!r}, num={self.num!r}, den={self.den!r}, delay_s={self.delay_s!r}, "
                f"kp={self.kp!r}, ki={self.ki!r}, lam={self.lam!r})")


def _f(lo, hi):
    """Floats in [lo, hi]; magnitudes below 1e-6 become 0 (tiny coefficients are the hostile strategies' job)."""
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False).map(
        lambda x: 0.0 if abs(x) < 1e-6 and lo <= 0.0 <= hi else x)


@st.composite
def root_sets(draw, n_min: int, n_max: int, re_lo: float, re_hi: float, im_hi: float = 3.0):
    """Real roots and complex pairs (a list of complex numbers closed under conjugation)."""
    n = draw(st.integers(n_min, n_max))
    roots: list[complex] = []
    while len(roots) < n:
        if n - len(roots) >= 2 and draw(st.booleans()):
            re, im = draw(_f(re_lo, re_hi)), draw(_f(0.1, im_hi))
            roots += [complex(re, im), complex(re, -im)]
        else:
            roots.append(complex(draw(_f(re_lo, re_hi)), 0.0))
    return roots


def _terms_of_roots(roots, gain: float = 1.0) -> tuple[tuple[float, float], ...]:
    c = np.real(np.poly(roots)) * gain if roots else np.array([gain])
    c = np.atleast_1d(c)
    return tuple((float(v), float(len(c) - 1 - i)) for i, v in enumerate(c) if v != 0.0)


@st.composite
def rational_plants(draw, n_max: int = 5, re_lo: float = -4.0, re_hi: float = -0.05, integrator: bool = False,
                    n_min: int = 1, strictly_proper: bool = False):
    """(num terms, den terms) of a proper integer-order plant with the poles in [re_lo, re_hi] (+ 0)."""
    poles = draw(root_sets(n_min, n_max, re_lo, re_hi))
    if integrator:
        poles = poles + [0j]
    nz = draw(st.integers(0, min(len(poles) - int(strictly_proper), 3)))
    zeros = draw(root_sets(nz, nz, -5.0, 2.0)) if nz else []
    zeros = zeros[: len(poles)]
    gain = 10 ** draw(_f(-1.0, 1.5)) * draw(st.sampled_from([1.0, 1.0, 1.0, -1.0]))
    return _terms_of_roots(zeros, gain), _terms_of_roots(poles)


@st.composite
def fo_plants(draw, commensurate: bool):
    """A FO plant ``b / (c2 s^a2 + c1 s^a1 + c0)``, orders multiples of 1/m (or arbitrary reals)."""
    if commensurate:
        m = draw(st.sampled_from([2, 3, 4, 5, 10]))
        a2 = draw(st.integers(m + 1, 5 * m // 2)) / m
        a1 = draw(st.integers(1, int(round(a2 * m)) - 1)) / m
    else:
        m = None
        a2 = draw(_f(1.05, 2.5))
        a1 = draw(_f(0.05, a2 - 0.05))
    c2, c1, c0 = draw(_f(0.05, 3.0)), draw(_f(0.05, 3.0)), draw(_f(0.2, 3.0))
    b = draw(_f(0.2, 3.0))
    return ((b, 0.0),), ((c2, a2), (c1, a1), (c0, 0.0)), m


@st.composite
def loop_cases(draw, kinds=LOOP_KINDS, kp_range=(0.05, 20.0), ki_range=(0.01, 20.0)):
    """A random loop of one of ``kinds`` (see LOOP_KINDS) with a PI or FO-PI controller."""
    kind = draw(st.sampled_from(kinds))
    delay = 0.0
    lam = 1.0
    if kind in ("rational", "rational_delay"):
        num, den = draw(rational_plants(strictly_proper=kind == "rational_delay" and draw(st.integers(0, 9)) > 0))
        if kind == "rational_delay":
            delay = draw(_f(0.01, 2.0))
    elif kind == "high_degree":
        num, den = draw(rational_plants(n_min=8, n_max=20, re_lo=-10.0, re_hi=-0.1))
    elif kind == "unstable":
        num, den = draw(rational_plants(re_lo=-3.0, re_hi=1.5))
    elif kind == "integrator":
        num, den = draw(rational_plants(n_max=4, integrator=True))
    else:
        num, den, m = draw(fo_plants(commensurate=kind == "fo_commensurate"))
        lam = draw(st.integers(1, 2 * m - 1)) / m if m else draw(_f(0.1, 1.9))
    if kind in ("rational", "unstable", "integrator") and draw(st.booleans()):
        lam = draw(st.sampled_from([0.5, 1.5, 0.8, 1.2]))  # FO-PI on an integer plant (commensurate)
    kp, ki = draw(_f(*kp_range)), draw(_f(*ki_range))
    return LoopCase(kind, num, den, delay, kp, ki, lam)
