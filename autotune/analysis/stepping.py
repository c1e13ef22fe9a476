"""Time stepping of FO-PI / PI loops: every linear block discretised exactly for
piecewise-linear signals (first-order hold), the loop closed sample by sample.

For a block with ramp response R(t) and step response S(t), a signal given by its samples
``x_j`` at ``t_j = j h`` and linear in between produces at ``t_n``

    out_n = kappa0_n x_0 + sum_{j=1..n} k_{n-j} x_j,
    k_0 = R(h)/h,  k_m = (R((m+1)h) - 2 R(m h) + R((m-1)h)) / h,
    kappa0_n = S(n h) - (R(n h) - R((n-1)h)) / h            (the half hat at t = 0).

- ``Ki / s**lam`` gives the product-trapezoidal weights (``R = t^(lam+1)/Gamma(lam+2)``),
  computed without cancellation (a binomial series for the second differences).
- An integer-order plant (with dead time) is exact: its kernels are ``C Phi^m z`` from
  matrix exponentials, so the stiff -1333 rad/s mode of the seed plant costs nothing.
- The only error is the linear interpolation of e and u: second order in h for smooth
  signals, less when they start like ``t^gamma`` (gamma not an integer): :func:`stated_order`.
  Product integration of a kernel ``~ t^(kappa - 1)`` (``kappa = lam`` for the controller,
  the plant's relative degree beta for G) against an input with a ``t^gamma`` start errs by
  ``h^(1 + gamma)`` over the whole response (the first cells' defect, carried on by the kernel)
  and by ``h^(kappa + gamma)`` at the first samples. The signals start with ``t^lam`` (u, from the
  integral action) and ``t^beta`` (y, e and, through Kp, u), so the order is
  ``min(2, 1 + lam, 1 + beta, lam + beta, 2 beta, [2 lam])`` over the non-integer ones (2 beta only
  with Kp != 0; 2 lam on a biproper loop, where e jumps at t = 0 and carries ``t^lam`` from the
  start). Measured: 0.56, 0.99, 1.40 for lam = 0.3, 0.5, 0.7 on G = 1 (2 lam); 1.60, 0.98, 0.57 for
  beta = 0.8, 0.5, 0.3 (2 beta). For gamma just above 1 the ``h^(1 + gamma)`` term decays slowly
  against ``h^2`` and the observed order approaches 2 from below (1.80, 1.85, 1.88, 1.91 over
  h = 1e-2 .. 6.25e-4 for beta = lam = 1.3).
- Fractional-order plants get their kernels from the exact inverse Laplace transform
  (:mod:`autotune.analysis.fo_kernels`).
- Linear loop: the convolution equations form a lower-triangular Toeplitz system,
  solved by power-series inversion with FFTs (Newton iteration), O(N log N).
"""

from __future__ import annotations

import math

import numpy as np

from autotune.analysis.matrices import controllable_form, expm
from autotune.analysis.plant_cache import kernel_cache
from autotune.analysis.special import even_binoms
from autotune.analysis.unstable_weighting import grows, input_scale, weighted_solve
from autotune.errors import AnalysisError, ModelError
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF


# ----- the order of the error ------------------------------------------------------------------

def _fractional(x: float) -> bool:
    return abs(x - round(x)) > 1e-9


def stated_order(plant: FractionalTF, controller: FOPID) -> float:
    """The order p of the stepping's error in h (``max |y_h - y| = O(h^p)``, and u, e alike: e = r - y
    and u carries Kp e) for step inputs; see the module notes for the derivation.

    ``L = lam`` when the integral action is on and lam is not an integer, ``B`` = the plant's
    relative degree beta (of its strictly proper part when biproper) when not an integer; a
    term with an integer exponent is absent (the linear interpolation is exact on it). With derivative action
    the relative degree BM of ``Kd s^mu G/(tf s + 1)`` (:mod:`autotune.analysis.derivative_action`) adds
    ``1 + BM`` for y and e; u's derivative part under an ideal derivative of order mu >= 1 is a second
    difference (second order away from t = 0, where u is singular)."""
    n0, d0, _ = plant.split_delay()
    inf = math.inf
    big = inf
    biproper = False
    if not n0.is_zero:
        beta = d0.degree - n0.degree
        if abs(beta) < 1e-12:   # biproper: the strictly proper rest N0 - g_inf D0 sets beta
            biproper = True
            lead = sum(t.coef for t in n0.terms if t.order == n0.degree) / sum(
                t.coef for t in d0.terms if t.order == d0.degree)
            rest = n0 - d0.scale(lead)
            beta = d0.degree - rest.degree if not rest.is_zero else 0.0
        big = beta if (beta > 0 and _fractional(beta)) else inf
    lam = controller.lam
    L = lam if (controller.ki != 0.0 and _fractional(lam)) else inf
    B = big
    terms = [2.0, 1.0 + L, 1.0 + B, L + B]
    if biproper:
        terms.append(2.0 * L)
    if controller.kp != 0.0:
        terms.append(2.0 * B)
    if controller.kd != 0.0:
        # the derivative's block M = Kd s^mu G/(tf s + 1) acts on e (which jumps at t = 0) as the plant does on u;
        # with its relative degree BM fractional the order is 1 + BM (measured: 1.58 for BM = 0.6, with and
        # without integral action and dead time; 1.35 for BM = 0.3, over h = 1e-3 .. 1.25e-4)
        bm = beta - controller.mu + (1.0 if controller.tf_s else 0.0) if not n0.is_zero else inf
        terms.append(1.0 + bm if (bm > 0 and _fractional(bm)) else inf)
    return float(min(terms))


# ----- kernels of blocks ----------------------------------------------------------------------

def _second_difference_power(a: float, m: np.ndarray, m_series: int = 64) -> np.ndarray:
    """``(m+1)^a - 2 m^a + (m-1)^a`` for integers m >= 1, accurate for large m.

    Direct below ``m_series`` (cancellation ~ eps m^2 < 1e-12); above it the even binomial
    series ``2 m^a sum_k binom(a, 2k) m^(-2k)`` in Horner form, with enough terms that the
    first one left out is below 1e-17 of the sum.
    """
    m = np.asarray(m, dtype=float)
    out = np.empty(m.shape)
    small = m < m_series
    ms = m[small]
    out[small] = (ms + 1) ** a - 2 * ms**a + (ms - 1) ** a
    ml = m[~small]
    if ml.size:
        n_terms = int(math.ceil(17.0 / math.log10(m_series * m_series))) + 1
        b = even_binoms(a, n_terms)
        x2 = 1.0 / (ml * ml)
        acc = np.full(ml.shape, b[n_terms])
        for k in range(n_terms - 1, 0, -1):
            acc = acc * x2 + b[k]
        out[~small] = 2.0 * ml**a * acc * x2
    return out


@kernel_cache   # the same for every design of a search on one grid (bounded, by content)
def fractional_integral_kernels(lam: float, h: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(k, kappa0)`` of ``s**-lam`` (lam > 0) on n + 1 samples of step h: h^lam times the step-free sequences of
    :func:`_kernel_shapes`."""
    scale = h**lam / math.gamma(lam + 2.0)
    second, start = _kernel_shapes(lam, n)
    k = np.empty(n + 1)
    k[0] = scale
    k[1:] = scale * second[:n]
    kappa0 = np.zeros(n + 1)
    kappa0[1:] = h**lam * start[:n]
    return k, kappa0


_SHAPES: dict = {}


def _kernel_shapes(lam: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``((m+1)^a - 2 m^a + (m-1)^a, m^lam / Gamma(lam+1) - (m^a - (m-1)^a) / Gamma(lam+2))`` for m = 1..(at least)
    n, a = lam + 1: the kernels without their factors of h (``kappa0_m = h^lam [...]``). Memoised for the last few lam
    with the longest n asked (each element depends on m alone: a prefix is the shorter run's sequence to the bit, so
    the search's fine window, h/16, takes its kernels from the coarse window's of the same design)."""
    hit = _SHAPES.get(lam)
    if hit is not None and hit[0].size >= n:
        return hit
    a = lam + 1.0
    m = np.arange(1, n + 1)
    nn = m.astype(float)
    out = (_second_difference_power(a, m),
           nn**lam / math.gamma(lam + 1.0) - (nn**a - (nn - 1) ** a) / math.gamma(lam + 2.0))
    if n <= _MAX_SHAPE_SAMPLES:   # (a long reference run's are not kept: 16 MB per million samples)
        if len(_SHAPES) >= 8:
            _SHAPES.clear()
        _SHAPES[lam] = out
    return out


_MAX_SHAPE_SAMPLES = 20_000


def _state_space(plant: FractionalTF):
    """Controllable canonical realisation of a rational N0/D0 (proper), and its dead time."""
    n0, d0, delay = plant.split_delay()
    if not (n0.is_integer_order and d0.is_integer_order):
        raise AnalysisError(
            "the stepping mode needs an integer-order plant (the controller may be fractional); "
            "use method='reference' for fractional-order plants"
        )
    if n0.degree > d0.degree:
        raise ModelError("the stepping mode needs a proper plant (numerator degree at most the denominator's)")
    den = d0.polynomial_coefficients()
    num = n0.polynomial_coefficients(den.size - 1)
    A, B, C, D = controllable_form(num, den)
    d_direct = D[0, 0]
    return A, B, C, float(d_direct), float(delay)


def _segment(A: np.ndarray, B: np.ndarray, T: float):
    """State map over time T with an input linear from u_a (at 0) to u_b (at T):
    ``x(T) = Phi x(0) + G_a u_a + G_b u_b``."""
    nd = A.shape[0]
    M = np.zeros((nd + 2, nd + 2))
    M[:nd, :nd] = A * T
    M[:nd, nd] = B[:, 0] * T
    M[nd, nd + 1] = 1.0
    E = expm(M)
    phi = E[:nd, :nd]
    g_const = E[:nd, nd]        # response to u = 1 constant
    g_ramp = E[:nd, nd + 1]     # response to u = s / T (0 -> 1)
    return phi, g_const - g_ramp, g_ramp


def _propagate(row: np.ndarray, phi: np.ndarray, n: int) -> np.ndarray:
    """``[row, row Phi, row Phi^2, ...]`` (n rows) by doubling: log2(n) matrix products."""
    out = np.empty((n, row.size))
    if n == 0:
        return out
    out[0] = row
    filled, power = 1, phi.copy()
    while filled < n:
        take = min(filled, n - filled)
        out[filled:filled + take] = out[:take] @ power
        filled += take
        power = power @ power
    return out


@kernel_cache   # the same for every design of a search on one grid (bounded, by content)
def plant_kernels(plant: FractionalTF, h: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(k, kappa0)`` of a plant with dead time for linear-in-step inputs: exact (matrix
    exponentials) for integer orders; from the inverse Laplace transform for fractional ones."""
    n0, d0, _ = plant.split_delay()
    if not (n0.is_integer_order and d0.is_integer_order):
        from autotune.analysis.fo_kernels import fo_plant_kernels

        return fo_plant_kernels(plant, h, n)
    A, B, C, D, delay = _state_space(plant)
    nd = A.shape[0]
    k = np.zeros(n + 1)
    kappa0 = np.zeros(n + 1)
    shift = int(math.floor(delay / h + 1e-9))
    frac = delay - shift * h
    if abs(frac) < 1e-12 * max(h, delay):
        frac = 0.0
    if shift > n:  # the dead time outlasts the grid: the plant's output is still zero at its last sample
        return k, kappa0
    if nd == 0:  # a pure gain (with delay)
        if frac:
            raise AnalysisError("a static plant with a dead time that is not a multiple of dt_s: choose dt_s")
        k[shift] = D
        kappa0[shift] = D
        return k, kappa0
    phi, ga, gb = _segment(A, B, h)
    z = phi @ gb + ga           # state at the end of a unit hat (from 0 state)
    cvec = C[0]
    if frac == 0.0:
        rows = _propagate(cvec, phi, max(n - shift, 0))
        # k_0 = C gb + D; k_m = C Phi^(m-1) z; kappa0_0 = D; kappa0_m = C Phi^(m-1) ga
        seq_k = np.empty(n + 1 - shift)
        seq_c = np.empty(n + 1 - shift)
        seq_k[0] = cvec @ gb + D
        seq_c[0] = D
        if n - shift > 0:
            seq_k[1:] = rows @ z
            seq_c[1:] = rows @ ga
        k[shift:] = seq_k[: n + 1 - shift]
        kappa0[shift:] = seq_c[: n + 1 - shift]
        return k, kappa0
    if D != 0.0:
        raise AnalysisError("a biproper plant with a dead time that is not a multiple of dt_s: choose dt_s")
    # fractional delay frac in (0, h): response to the hat centred at t_j, read at t_n - frac
    tau = h - frac
    e_tau, ga_t, gb_t = _segment(A, B, tau)     # over tau: input linear from u_a to u_b
    x_rise = gb_t * (tau / h)                   # rising half, read tau in: input 0 -> tau/h
    x_fall = e_tau @ gb + ga_t + gb_t * (1.0 - tau / h)   # full rising half, then 1 -> 1 - tau/h
    after = e_tau @ z                           # hat finished, then tau more
    rows = _propagate(cvec, phi, max(n - shift, 0))
    seq_k = np.zeros(n + 1 - shift)
    seq_c = np.zeros(n + 1 - shift)
    seq_k[0] = cvec @ x_rise
    if seq_k.size > 1:
        seq_k[1] = cvec @ x_fall
    if seq_k.size > 2:
        seq_k[2:] = rows[: seq_k.size - 2] @ after
    # half hat at 0 (value 1 -> 0 over h), read at (m h - frac)
    x_half = ga_t + gb_t * (1.0 - tau / h)     # from rest, input 1 -> 1 - tau/h over tau
    # the half hat starts at t_0 = 0: delayed, it is still zero at the first sample (t = -frac)
    if seq_c.size > 1:
        seq_c[1] = cvec @ x_half
    if seq_c.size > 2:
        seq_c[2:] = rows[: seq_c.size - 2] @ (e_tau @ ga)
    k[shift:] = seq_k[: n + 1 - shift]
    kappa0[shift:] = seq_c[: n + 1 - shift]
    return k, kappa0


# ----- power series -----------------------------------------------------------------------------

def _conv(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """First n coefficients of the product of two series (FFT)."""
    size = fast_len(len(a[:n]) + len(b[:n]) - 1)
    return _irfft(_rfft(a[:n], size) * _rfft(b[:n], size), size)[:n]


def series_inverse(a: np.ndarray, n: int, direct: bool = False) -> np.ndarray:
    """First n coefficients of ``1 / a(z)`` (a_0 != 0) by Newton's iteration, log2(n) rounds.

    From b (correct to m/2 terms) to m terms: ``b += b (1 - a b)``, where ``1 - a b``
    vanishes below m/2. Both products are needed only at indices m/2..m: with FFTs (the default), cyclic
    convolutions of length m suffice (their wrap-around lands below m/2); ``direct``: exact convolutions (short
    grids, where they are faster; the triangular Toeplitz system ``A x = b`` is ``x = A^-1 b``).
    """
    if a[0] == 0:
        raise AnalysisError("series_inverse: leading coefficient is zero")
    a = np.asarray(a, dtype=float)
    b = np.zeros(n)
    b[0] = 1.0 / a[0]
    half = 1
    while half < n:
        m = min(2 * half, n)
        if direct:
            t = np.convolve(a[:m], b[:half])[half:m]
            b[half:m] = -np.convolve(b[:half], t)[: m - half]
        else:
            size = fast_len(m) if m > 64 else m
            # cyclic length must be >= m; products have degree < 1.5 m, wrap-around below m/2
            fb = _rfft(b[:half], size)
            ab = _irfft(_rfft(a[:m], size) * fb, size)
            t = np.zeros(size)
            t[half:m] = -ab[half:m]
            b[half:m] = _irfft(_rfft(t, size) * fb, size)[half:m]
        half = m
    return b


#: transforms longer than this use scipy.fft with threads (imported then: the search's grids never reach it)
THREADED_FFT_SIZE = 1 << 16


def _rfft(x: np.ndarray, size: int) -> np.ndarray:
    if size > THREADED_FFT_SIZE:
        from scipy import fft as sfft

        return sfft.rfft(x, size, workers=-1)
    return np.fft.rfft(x, size)


def _irfft(f: np.ndarray, size: int) -> np.ndarray:
    if size > THREADED_FFT_SIZE:
        from scipy import fft as sfft

        return sfft.irfft(f, size, workers=-1)
    return np.fft.irfft(f, size)


def fast_len(n: int) -> int:
    """The smallest 5-smooth integer (2^a 3^b 5^c) >= n: a length the FFT takes fast (``next_fast_len``)."""
    best = 1 << max(n - 1, 0).bit_length()   # the next power of 2
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            q = p35 << max(0, (n - 1) // p35).bit_length()   # p35 * 2^k, the first >= n
            if q >= n:
                best = min(best, q)
            p35 *= 3
        p5 *= 5
    return best


class _Spectra:
    """Truncated products of series of one length n, sharing an FFT size and cached spectra."""

    def __init__(self, n: int):
        self.n = n
        self.size = fast_len(2 * n - 1)

    def spec(self, x: np.ndarray) -> np.ndarray:
        return _rfft(x[: self.n], self.size)

    def back(self, f: np.ndarray) -> np.ndarray:
        return _irfft(f, self.size)[: self.n]


# ----- the loop ---------------------------------------------------------------------------------

def input_signals(which: str, n: int, signals: dict | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(r, d, dout)`` samples: a unit step on ``which``, or the arrays in ``signals``
    (keys ``r``, ``d`` (load at the plant input), ``dout`` (at the output); missing = 0)."""
    if signals is None:
        ones, zeros = np.ones(n + 1), np.zeros(n + 1)
        return (ones if which == "setpoint" else zeros, ones if which == "load" else zeros,
                ones if which == "output" else zeros)
    unknown = set(signals) - {"r", "d", "dout"}
    if unknown:
        raise ModelError(f"unknown input signal(s) {sorted(unknown)}; use r, d, dout")
    out = []
    for key in ("r", "d", "dout"):
        x = np.asarray(signals.get(key, np.zeros(n + 1)), dtype=float)
        if x.shape != (n + 1,):
            raise ModelError(f"input signal {key} has {x.size} samples; the time grid has {n + 1}")
        if not np.all(np.isfinite(x)):
            raise ModelError(f"input signal {key} has NaN or inf samples")
        out.append(x)
    return tuple(out)


def stepping_linear(plant: FractionalTF, controller: FOPID, which: str, t_s: np.ndarray,
                    signals: dict | None = None, kernel_samples: int | None = None):
    """Samples (y, u, e, r) of a linear FO-PID loop (derivative action: :mod:`autotune.analysis.derivative_action`)
    for a unit step ``which`` or given ``signals`` (piecewise linear between samples: exact for such inputs up to the loop's
    own interpolation). ``kernel_samples`` (>= the grid's): the plant's kernels are taken as the
    prefix of those on that longer grid (cached per plant), so windows of any length share one
    kernel computation: the kernel of sample m does not depend on the grid's length (exactly for
    integer-order plants; for fractional-order ones to their inverse Laplace's accuracy, ~1e-10)."""
    n = len(t_s) - 1
    h = float(t_s[1] - t_s[0])
    if kernel_samples is not None and kernel_samples > n:
        kg, cg = (x[: n + 1] for x in plant_kernels(plant, h, kernel_samples))
    else:
        kg, cg = plant_kernels(plant, h, n)
    cg = cg - kg                                   # the half-hat correction, times x_0
    kp, ki, lam = controller.kp, controller.ki, controller.lam
    if ki != 0.0:
        kc, cc = fractional_integral_kernels(lam, h, n)
        cc = cc - kc
    else:
        kc, cc = np.zeros(n + 1), np.zeros(n + 1)
    km = cm = None
    if controller.kd != 0.0:   # the derivative reaches y through the plant: M = Kd s^mu G/(tf s + 1) on e
        from autotune.analysis.derivative_action import loop_derivative_kernels

        km, cm = loop_derivative_kernels(plant, controller, h, n, kernel_samples)

    def solve(kg, cg, kc, cc, kp, ki, r, d, dout, weight):
        return _solve_linear(kg, cg, kc, cc, kp, ki, r, d, dout, weight, km, cm)

    r, d, dout = input_signals(which, n, signals)
    scale = 1.0 if signals is None else input_scale(r, d, dout)   # (a unit step's: 1)
    y, u, e = solve(kg, cg, kc, cc, kp, ki, r, d, dout, None)
    if not _plainly_fine(kg, kc, kp, ki, y, u, e, scale, km) and (
            grows(y, u, r, d, dout, scale) or _rounding(kg, kc, kp, ki, y, u, e, r, d, dout, 0.0, h, km,
                                                        scale) > ROUNDING_LIMIT):
        # an unstable loop (or plant): the FFT products err by ~1e-16 of the largest (latest) sample
        # everywhere, which swamps the early samples. Weight every sequence by e^{-sigma t} (convolutions
        # commute with it) so the weighted solution stays O(1), solve, and unweight.
        y, u, e, sigma = weighted_solve(solve, kg, cg, kc, cc, kp, ki, r, d, dout, h)
        worst = _rounding(kg, kc, kp, ki, y, u, e, r, d, dout, sigma, h, km)
        if worst > ROUNDING_LIMIT:
            raise AnalysisError(
                f"the stepping mode would carry rounding errors up to {worst:.2g} (relative) over t_final_s = "
                f"{t_s[-1]:g} s: the plant's convolution kernels grow faster than the closed-loop response "
                "(open-loop unstable); shorten t_final_s (or use method='reference' for a delay-free loop)")
    if controller.kd != 0.0:
        from autotune.analysis.derivative_action import derivative_output

        with np.errstate(over="ignore", invalid="ignore"):
            u = u + derivative_output(controller, e, h)
    return y, u, e, r


#: the relative rounding error the linear stepping accepts at any sample (a priori bound, see below)
ROUNDING_LIMIT = 1e-6
_EPS = float(np.finfo(float).eps)


def _plainly_fine(kg, kc, kp, ki, y, u, e, scale: float, km) -> bool:
    """True when sums of squares prove what :func:`grows` and :func:`_rounding` would find: no sample of y or u
    above 1e6 times the inputs' scale (``|x_i| <= ||x||``) and the rounding bound below ROUNDING_LIMIT (its envelope's
    norm is at most ``sqrt(||y||^2 + ||u||^2 + ||e||^2)``); False: not proved (they decide). Five dot products
    instead of their dozen passes, for a stable loop's run."""
    if km is not None or len(y) < 2:
        return False
    sy, su = float(y.dot(y)), float(u.dot(u))
    sx = sy + su + float(e.dot(e))
    if not (math.isfinite(sx) and math.sqrt(sy + su) <= 1e6 * scale):
        return False
    n = len(y)
    x0 = max(abs(float(y[0])), abs(float(u[0])), abs(float(e[0])))
    bound = _EPS * math.log2(2 * n) * _kernel_norm(kg[:n], kc[:n], kp, ki) * math.sqrt(sx) / max(x0, scale)
    return bound <= ROUNDING_LIMIT * (1 - 1e-9)


def _kernel_norm(kg, kc, kp, ki) -> float:
    """``|kg|_2 (1 + |Kp| + |Ki| |kc|_2)``: the loop's kernels in :func:`_rounding`'s bound."""
    return float(np.linalg.norm(kg)) * (1.0 + abs(kp) + abs(ki) * float(np.linalg.norm(kc)))


def _rounding(kg, kc, kp, ki, y, u, e, r, d, dout, sigma, h, km=None, scale=None) -> float:
    """A bound on the FFT rounding at every sample: ``eps log2(N) |k|_2 |x|_2`` of the weighted
    sequences (Cauchy-Schwarz on each product), unweighted, against the response's envelope so far
    (its running maximum: zero crossings of a growing oscillation are not a loss). It is small
    unless the plant is open-loop unstable (kernels growing faster than the closed-loop response:
    the convolutions then cancel ``e^{(a - b) T}``, a loss no weighting removes). Returns the worst
    relative bound; about 0.1 ms per 4000 samples."""
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        x = np.maximum(np.maximum(np.abs(y), np.abs(u)), np.abs(e))
        bad = ~(x <= 1e300)
        n = int(np.argmax(bad)) if bad.any() else len(y)   # beyond: an overflow, cut and reported by the caller
        if n < 2:
            return 0.0
        x, kg, kc = x[:n], kg[:n], kc[:n]
        if scale is None:
            scale = input_scale(r, d, dout)
        c = _EPS * math.log2(2 * n)
        km = np.zeros(n) if km is None else km[:n]
        if sigma == 0.0:   # unweighted (the common, stable case): the bound is one number over the smallest envelope
            k_norm = _kernel_norm(kg, kc, kp, ki)
            if km.any():   # (+ 0.0 for none: the same number)
                k_norm += float(np.linalg.norm(km))
            return c * k_norm * float(np.linalg.norm(x)) / max(float(x[0]), scale)
        w = np.exp(-sigma * np.arange(n) * h)
        k_norm = _kernel_norm(kg * w, kc * w, kp, ki) + float(np.linalg.norm(km * w))
        bound = c * k_norm * float(np.linalg.norm(x * w)) / w
        rel = bound / np.maximum(np.maximum.accumulate(x), scale)   # against the envelope so far
    return float(np.max(rel))


def _solve_linear(kg, cg, kc, cc, kp, ki, r, d, dout, weight, km=None, cm=None):
    """The FFT solution of the linear loop; with ``weight`` (``w_n = e^{-sigma t_n}``) every sequence is
    weighted and the result returned weighted too. ``km, cm``: the kernels of the derivative's block
    ``M = Kd s^mu G/(tf s + 1)`` (:mod:`autotune.analysis.derivative_action`), which adds ``M e`` to y; the
    u returned is then the PI part alone."""
    n1 = len(r)
    if n1 <= DIRECT_MAX_SAMPLES and km is None and weight is None:   # (a PI loop: no derivative's terms)
        return _solve_linear_direct(kg, cg, kc, cc, kp, ki, r, d, dout, None, None)
    if km is None:
        km, cm = np.zeros(n1), np.zeros(n1)
    km, cm = km[:n1], cm[:n1]
    if weight is not None:
        kg, cg, kc, cc, km, cm, r, d, dout = (x * weight for x in (kg, cg, kc, cc, km, cm, r, d, dout))
    if n1 <= DIRECT_MAX_SAMPLES:
        return _solve_linear_direct(kg, cg, kc, cc, kp, ki, r, d, dout, km, cm)
    n = n1 - 1
    D0 = kg[0] + cg[0]                             # y_0 = D0 (u_0 + d_0) + M0 e_0: direct feedthrough
    e0 = (r[0] - dout[0] - D0 * d[0]) / _well_posed(1.0 + D0 * kp + km[0] + cm[0], D0 * kp + km[0] + cm[0])
    u0 = kp * e0 + ki * (kc[0] + cc[0]) * e0
    sp = _Spectra(n + 1)
    f_kg, f_kc, f_km = sp.spec(kg), sp.spec(kc), sp.spec(km)
    # A e = rhs with A = 1 + kg * (kp + ki kc) + km
    A = sp.back(f_kg * (kp + ki * f_kc)) + km
    A[0] += 1.0
    rhs = r - dout - sp.back(f_kg * sp.spec(d + ki * e0 * cc)) - cg * (u0 + d[0]) - cm * e0
    e = _conv(series_inverse(A, n + 1), rhs, n + 1)
    e[0] = e0                                      # the first equation's own value (a jump into e, or none)
    u = kp * e + ki * (sp.back(f_kc * sp.spec(e)) + cc * e[0])
    y = sp.back(f_kg * sp.spec(u + d)) + cg * (u[0] + d[0]) + sp.back(f_km * sp.spec(e)) + cm * e[0] + dout
    return y, u, e


def _well_posed(one_plus_l_inf: float, l_inf: float) -> float:
    """``1 + L(inf)``, the loop's first equation's factor, or a typed error where it vanishes to rounding (the
    loop's direct feedthrough cancels the feedback: no step response; e.g. a biproper derivative's block
    Kd s^mu G/(tf s + 1) with L(inf) = -1)."""
    if not abs(one_plus_l_inf) > 1e-12 * max(1.0, abs(l_inf)):
        raise AnalysisError(f"the loop is ill-posed: 1 + L(inf) = {one_plus_l_inf:.3g} (L(inf) = {l_inf:.6g}), so "
                            "the closed loop has no step response; the stepping mode cannot start")
    return one_plus_l_inf


#: grids of at most this many samples are solved directly (np.convolve, no FFT): the ~50 FFT calls of the
#: power-series route cost ~0.3 ms of dispatch there (the search's peak-|u| window)
DIRECT_MAX_SAMPLES = 256


def _solve_linear_direct(kg, cg, kc, cc, kp, ki, r, d, dout, km, cm):
    """:func:`_solve_linear` for short grids, the same equations without FFTs (agree to rounding); ``km = cm =
    None``: no derivative's block (its terms, all zero, left out)."""
    n = len(r)

    def conv(a, b):
        return np.convolve(a[:n], b[:n])[:n]

    D0 = kg[0] + cg[0]
    m0 = 0.0 if km is None else km[0] + cm[0]
    e0 = (r[0] - dout[0] - D0 * d[0]) / _well_posed(1.0 + D0 * kp + m0, D0 * kp + m0)
    u0 = kp * e0 + ki * (kc[0] + cc[0]) * e0
    A = kp * kg[:n] + ki * conv(kg, kc)   # A e = rhs with A = 1 + kg * (kp + ki kc) + km
    if km is not None:
        A = A + km[:n]
    A[0] += 1.0
    rhs = r - dout - conv(kg, d + ki * e0 * cc) - cg[:n] * (u0 + d[0])
    if km is not None:
        rhs = rhs - cm[:n] * e0
    e = conv(series_inverse(A, n, direct=True), rhs)
    u = kp * e + ki * (conv(kc, e) + cc[:n] * e[0])
    y = conv(kg, u + d) + cg[:n] * (u[0] + d[0])
    if km is not None:
        y = y + conv(km, e) + cm[:n] * e[0]
    return y + dout, u, e
