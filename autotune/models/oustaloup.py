"""Oustaloup and refined-Oustaloup realisations of ``s**alpha``: flagged approximations.

Everything built here *approximates* a fractional operator over a finite band
``[w_lo_rad_s, w_hi_rad_s]`` and says so: each result carries a note naming the
method, band and order (``"Oustaloup N=5 on 1e-3..1e3 rad/s"``). Nothing in autotune
uses these by default; exact analysis stays exact. Use them to implement or export a
controller, never to decide a margin or a stability verdict.

Numerics: an approximation is kept in product (zero/pole) form and realised as
first-order state-space sections (second-order only for a complex pair); no
polynomial of high degree is multiplied out. Expanded coefficients may look harmless
in continuous time, but discretising them fails badly (Tustin of the expanded N=5 filter
is off by 4e4 and can be unstable) and they overflow for wide bands
(``tests/test_oustaloup.py`` shows both). Integer parts of orders stay exact.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import control
import numpy as np

from autotune.errors import ModelError
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF

_METHODS = {"oustaloup": "oustaloup", "refined-oustaloup": "refined-oustaloup", "refined": "refined-oustaloup"}


def _real(alpha, name: str = "alpha") -> float:
    try:
        a = float("nan") if isinstance(alpha, bool) else float(alpha)
    except (TypeError, ValueError):
        a = float("nan")
    if not math.isfinite(a):
        raise ModelError(f"{name} must be a finite real number, got {alpha!r}")
    return a


def _check_band(w_lo_rad_s, w_hi_rad_s) -> tuple[float, float]:
    lo, hi = _real(w_lo_rad_s, "w_lo_rad_s"), _real(w_hi_rad_s, "w_hi_rad_s")
    if lo <= 0:
        raise ModelError(f"band edges must be finite and > 0 rad/s, got {lo}..{hi}")
    if lo >= hi:
        raise ModelError(f"w_lo_rad_s must be below w_hi_rad_s, got {lo} >= {hi}")
    return lo, hi


def _check_n(n, name: str = "n") -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer, float)) or not float(n).is_integer() or n < 1:
        raise ModelError(f"{name} must be an integer >= 1, got {n!r}")
    return int(n)


def _check_method(method) -> str:
    if method not in _METHODS:
        raise ModelError(f"method must be 'oustaloup' or 'refined-oustaloup', got {method!r}")
    return _METHODS[method]


def _fmt(x: float) -> str:
    """``1e-3`` for powers of ten, ``%.4g`` otherwise."""
    e = math.log10(x)
    return f"1e{round(e)}" if abs(e - round(e)) < 1e-12 else f"{x:.4g}"


def _split(alpha: float, how: str) -> tuple[int, float]:
    """``alpha = k + f``: ``how="trunc"`` gives f in (-1, 1), ``"floor"`` f in [0, 1)."""
    if abs(alpha - round(alpha)) < 1e-12:  # as in QuasiPolynomial: 1.2 + 0.8 is 2
        return int(round(alpha)), 0.0
    k = math.floor(alpha) if how == "floor" else math.trunc(alpha)
    return int(k), round(alpha - k, 12)  # 2.2 and 1.2 share the fraction 0.2


@dataclass(frozen=True, slots=True)
class OustaloupApprox:
    """``s**alpha ~ s**integer_order * gain * prod (s + z_k)/(s + p_k) [* quadratic]``.

    Attributes
    ----------
    alpha, integer_order, fraction : float, int, float
        ``alpha = integer_order + fraction``; ``s**integer_order`` is exact, only the
        fraction is approximated (``fraction == 0``: nothing is).
    zeros_rad_s, poles_rad_s : tuple of float
        Corner frequencies (> 0): zeros at ``s = -zeros_rad_s``, poles at ``s = -poles_rad_s``.
    gain : float
        ``K`` (``w_hi**fraction`` for Oustaloup).
    band, n, method :
        ``(w_lo_rad_s, w_hi_rad_s)``, ``2n + 1`` pairs, ``"oustaloup"`` or ``"refined-oustaloup"``.
    approximation : str
        What produced it, e.g. ``"Oustaloup N=5 on 1e-3..1e3 rad/s for s^0.5"``.
    quadratic : tuple or None
        Refined method: ``((n2, n1, n0), (d2, d1, d0))`` of the second-order factor.
    """

    alpha: float
    integer_order: int
    fraction: float
    zeros_rad_s: tuple[float, ...]
    poles_rad_s: tuple[float, ...]
    gain: float
    band: tuple[float, float]
    n: int
    method: str
    approximation: str
    quadratic: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None

    @property
    def is_exact(self) -> bool:
        """True when ``alpha`` is an integer: nothing is approximated."""
        return self.fraction == 0.0

    def _root_sections(self) -> list[tuple[float, tuple, tuple]]:
        """Sections as ``(gain, zero roots, pole roots)``, at most two roots each.

        The refined factor's zero at the origin absorbs one exact integrator (when
        ``integer_order < 0``) so no pole/zero pair at 0 is left in a realisation.
        """
        secs = [(1.0, (-z,), (-p,)) for z, p in zip(self.zeros_rad_s, self.poles_rad_s)]
        k = self.integer_order
        if self.quadratic is not None:
            (n2, n1, n0), (d2, d1, d0) = self.quadratic
            zq = list(_quad_roots(n2, n1, n0))
            if k < 0 and 0.0 in zq:
                zq.remove(0.0)
                k += 1
            secs.append((n2 / d2, tuple(zq), _quad_roots(d2, d1, d0)))
        secs += [(1.0, (), (0.0,))] * max(-k, 0) + [(1.0, (0.0,), ())] * max(k, 0)
        if not secs:
            return [(self.gain, (), ())]
        g0, z0, p0 = secs[0]
        secs[0] = (self.gain * g0, z0, p0)
        return secs

    def zpk(self) -> tuple[float, np.ndarray, np.ndarray]:
        """``(gain, zeros, poles)``: roots in the s-plane, integer part as roots at 0."""
        g, zs, ps = 1.0, [], []
        for gi, z, p in self._root_sections():
            g, zs, ps = g * gi, zs + list(z), ps + list(p)
        return g, np.asarray(zs), np.asarray(ps)

    def freqresp(self, w_rad_s) -> np.ndarray:
        """Response at ``s = j w`` in product form (never multiplied-out polynomials)."""
        s = 1j * np.asarray(w_rad_s, dtype=float)
        out = np.ones(s.shape, dtype=complex)
        with np.errstate(divide="ignore", invalid="ignore"):
            for g, zs, ps in self._root_sections():
                out = out * g
                for z in zs:
                    out = out * (s - z)
                for p in ps:
                    out = out / (s - p)
        return out

    def sections(self) -> list:
        """First-order ``control.TransferFunction`` sections, gain folded in the first.

        The refined method's second-order factor is one section; an exact ``s**k``
        gives ``|k|`` sections ``1/s`` (or ``s``, improper, when ``k > 0``).
        """
        return [control.tf(np.real(g * np.atleast_1d(np.poly(z))), np.real(np.atleast_1d(np.poly(p))))
                for g, z, p in self._root_sections()]

    def state_space(self):
        """One ``control.StateSpace``: the series connection of the realised sections.

        Each section is realised on its own (first-order, ``B = |C|``): accurate for wide
        bands. ``integer_order > 0`` is improper on its own and raises ModelError.
        """
        if self.integer_order > 0:
            raise ModelError(f"s^{self.alpha:g} is improper (exact factor s^{self.integer_order}); "
                             "it has no state-space realisation on its own")
        return _series([_ss_roots(g, z, p) for g, z, p in self._root_sections()])

    def discretize(self, dt_s: float, method: str = "tustin", *, prewarp_rad_s: float | None = None,
                   as_state_space: bool = False):
        """Discretise section by section: a list of ``control.TransferFunction`` with ``dt``.

        ``method="tustin"`` is done exactly per section (a stable pole ``-p`` maps to
        ``(2/dt - p)/(2/dt + p)``, inside the unit circle; ``prewarp_rad_s`` prewarps);
        other methods go to ``control.sample_system`` (``"zoh"``, ``"foh"``, ...).
        ``as_state_space=True`` returns one discrete StateSpace (series of the sections).
        """
        dt = float(dt_s)
        if not math.isfinite(dt) or dt <= 0:
            raise ModelError(f"dt_s must be finite and > 0, got {dt_s!r}")
        if prewarp_rad_s is None:
            c = 2.0 / dt
        else:
            w0 = float(prewarp_rad_s)
            if not 0 < w0 < math.pi / dt:
                raise ModelError(f"prewarp_rad_s must be in (0, pi/dt), got {prewarp_rad_s!r}")
            c = w0 / math.tan(w0 * dt / 2)
        out = []
        for sec in self.sections():
            if method == "tustin":
                num, den = _bilinear(np.asarray(sec.num[0][0], float), np.asarray(sec.den[0][0], float), c)
                out.append(control.tf(num, den, dt))
            else:
                try:
                    out.append(control.sample_system(sec, dt, method=method))
                except Exception as exc:
                    raise ModelError(f"cannot discretise section {sec} with {method!r}: {exc}") from None
        return _series([control.ss(s) for s in out]) if as_state_space else out


def _oustaloup_pairs(f: float, lo: float, hi: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Oustaloup's corner frequencies for ``s**f`` on ``[lo, hi]``, ``k = -n..n``."""
    k = np.arange(-n, n + 1)
    log_lo, log_ratio = math.log(lo), math.log(hi) - math.log(lo)   # in logs: hi / lo may overflow
    zeros = np.exp(log_lo + log_ratio * (k + n + 0.5 * (1 - f)) / (2 * n + 1))
    poles = np.exp(log_lo + log_ratio * (k + n + 0.5 * (1 + f)) / (2 * n + 1))
    return zeros, poles


def oustaloup(alpha, w_lo_rad_s: float = 1e-3, w_hi_rad_s: float = 1e3, n: int = 5, *,
              integer_part: str = "trunc") -> OustaloupApprox:
    """Oustaloup's recursive approximation of ``s**alpha`` (an approximation, flagged).

    ``alpha = k + f`` with ``k`` exact and the fractional part approximated by

    ``s**f ~ K prod_{k=-n..n} (s + w'_k)/(s + w_k)``, ``K = w_h**f``,
    ``w'_k = w_b (w_h/w_b)**((k + n + (1 - f)/2)/(2n + 1))`` (zeros),
    ``w_k = w_b (w_h/w_b)**((k + n + (1 + f)/2)/(2n + 1))`` (poles),

    with ``w_b, w_h`` the band edges (A. Oustaloup et al., IEEE TCAS-I 47(1), 2000).
    Classic Oustaloup is inverse-symmetric: the approximation of ``s**-f`` is exactly
    the reciprocal of that of ``s**f``.

    Parameters
    ----------
    alpha : float
        Any real order.
    w_lo_rad_s, w_hi_rad_s, n :
        Band of the fit (rad/s; outside it the result is not trusted), ``2n + 1`` pairs.
    integer_part : {"trunc", "floor"}
        ``"trunc"``: ``f`` in (-1, 1) (``s**-1.2 = s**-1 * s**-0.2``);
        ``"floor"``: ``f`` in [0, 1) (``s**-1.2 = s**-2 * s**0.8``).
    """
    a = _real(alpha)
    lo, hi = _check_band(w_lo_rad_s, w_hi_rad_s)
    n = _check_n(n)
    if integer_part not in ("trunc", "floor"):
        raise ModelError(f"integer_part must be 'trunc' or 'floor', got {integer_part!r}")
    k, f = _split(a, integer_part)
    note = f"Oustaloup N={n} on {_fmt(lo)}..{_fmt(hi)} rad/s for s^{a:g}"
    if f == 0.0:
        return OustaloupApprox(a, k, 0.0, (), (), 1.0, (lo, hi), n, "oustaloup", f"exact s^{k} (integer order)")
    zeros, poles = _oustaloup_pairs(f, lo, hi, n)
    return OustaloupApprox(a, k, f, tuple(zeros.tolist()), tuple(poles.tolist()), hi ** f, (lo, hi), n,
                           "oustaloup", note)


def refined_oustaloup(alpha, w_lo_rad_s: float = 1e-3, w_hi_rad_s: float = 1e3, n: int = 5,
                      b: float = 10.0, d: float = 9.0, *, variant: str = "listing") -> OustaloupApprox:
    """Xue's refined (modified) Oustaloup filter of ``s**alpha`` (an approximation, flagged).

    ``alpha = k + f`` with ``k = floor(alpha)`` exact and ``f`` in [0, 1) approximated by
    (D. Xue, C. Zhao, Y.Q. Chen, "A modified approximation method of fractional order
    system", IEEE ICMA 2006; D. Xue, Y.Q. Chen, "A comparative introduction of four
    fractional order controller implementation schemes", 2005)

    ``s**f ~ (d w_h/b)**f * (d s**2 + b w_h s)/(d (1-f) s**2 + b w_h s + d f)
    * prod_{k=-n..n} (s + w'_k)/(s + w_k)``

    with the zero/pole pairs of ``variant``:

    - ``"listing"`` (default): as in the authors' published MATLAB listing
      ``new_fod`` (the same code ships in FOMCON): Oustaloup's formula on
      ``[w_b, w_h]``, ``w'_k = w_b (w_h/w_b)**((k + n + (1-f)/2)/(2n+1))``,
      ``w_k = w_b (w_h/w_b)**((k + n + (1+f)/2)/(2n+1))``.
    - ``"printed"``: the printed formula ``w_k = (b w_h/d)**((f + 2k)/(2n+1))``,
      ``w'_k = (d w_b/b)**((f - 2k)/(2n+1))``. It is dimensionally consistent only
      when ``w_b w_h = 1`` (then it is Oustaloup's formula on ``[d w_b/b, b w_h/d]``);
      other bands raise ModelError.

    As published, the filter has a constant gain offset in mid-band of about
    ``(d/b)**f`` ("listing") or ``(d/b)**(2f)`` ("printed") -- 0.46 dB / 0.92 dB for
    f = 0.5 -- in exchange for a much flatter phase up to the band edges; below about
    ``d f/(b w_h)`` rad/s the factor's zero at the origin takes over. Negative
    fractions are not used (``d f < 0`` would put a pole in Re s > 0), hence the floor.
    """
    a = _real(alpha)
    lo, hi = _check_band(w_lo_rad_s, w_hi_rad_s)
    n = _check_n(n)
    b, d = float(b), float(d)
    if not (math.isfinite(b) and math.isfinite(d) and b > 0 and d > 0):
        raise ModelError(f"b and d must be finite and > 0, got b={b}, d={d}")
    if variant not in ("listing", "printed"):
        raise ModelError(f"variant must be 'listing' or 'printed', got {variant!r}")
    k, f = _split(a, "floor")
    if f == 0.0:
        return OustaloupApprox(a, k, 0.0, (), (), 1.0, (lo, hi), n, "refined-oustaloup", f"exact s^{k} (integer order)")
    if variant == "listing":
        zeros, poles = _oustaloup_pairs(f, lo, hi, n)
    else:
        if abs(math.log(lo * hi)) > 1e-9:
            raise ModelError(f"the printed refined-Oustaloup formula needs w_lo*w_hi = 1, got {lo * hi:g}; "
                             "use variant='listing'")
        kk = np.arange(-n, n + 1)
        poles = (b * hi / d) ** ((f + 2 * kk) / (2 * n + 1))
        zeros = (d * lo / b) ** ((f - 2 * kk) / (2 * n + 1))
    quad = ((d, b * hi, 0.0), (d * (1 - f), b * hi, d * f))
    note = (f"refined Oustaloup (Xue, b={b:g}, d={d:g}, {variant}) N={n} on {_fmt(lo)}..{_fmt(hi)} rad/s"
            f" for s^{a:g}")
    return OustaloupApprox(a, k, f, tuple(zeros.tolist()), tuple(poles.tolist()), (d * hi / b) ** f, (lo, hi),
                           n, "refined-oustaloup", note, quad)


def _quad_roots(a: float, b: float, c: float) -> tuple:
    """Roots of ``a s^2 + b s + c`` without cancellation (real pair or conjugate pair)."""
    disc = b * b - 4 * a * c
    if disc >= 0:
        q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
        return (q / a, c / q + 0.0) if q != 0 else (0.0, 0.0)
    re, im = -b / (2 * a), math.sqrt(-disc) / (2 * abs(a))
    return (complex(re, im), complex(re, -im))


def _static(g: float):
    return control.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[float(g)]])


def _ss1(g: float, zero, pole: float):
    """``g (s - zero)/(s - pole)`` (or ``g/(s - pole)`` when zero is None), with ``B = |C|``."""
    dterm, r = (0.0, g) if zero is None else (g, g * (pole - zero))
    root = math.sqrt(abs(r))
    return control.ss([[pole]], [[root]], [[math.copysign(root, r)]], [[dterm]])


def _ss_roots(g: float, zeros, poles):
    """Series realisation of ``g prod (s - z) / prod (s - p)`` in small sections.

    Real poles get first-order sections (zeros and poles paired in order of
    magnitude); a complex pole pair gets one second-order section.
    """
    def split(rs):
        rs = [complex(r) for r in rs]
        return sorted((r.real for r in rs if r.imag == 0), key=abs), sorted((r for r in rs if r.imag > 0), key=abs)

    (zr, zc), (pr, pc) = split(zeros), split(poles)
    improper = ModelError("improper factor (more zeros than poles) has no state-space realisation")
    parts = []
    for p in pc:  # a complex pole pair takes a complex zero pair, else up to two real zeros
        if zc:
            zz = [zc[0], zc.pop(0).conjugate()]
        else:
            zz, zr = zr[:2], zr[2:]
        parts.append((zz, [p, p.conjugate()]))
    for z in zc:  # a complex zero pair left over needs two real poles
        if len(pr) < 2:
            raise improper
        parts.append(([z, z.conjugate()], [pr.pop(0), pr.pop(0)]))
    if len(zr) > len(pr):
        raise improper
    systems = []
    for i, p in enumerate(pr):
        systems.append(_ss1(g if not systems else 1.0, zr[i] if i < len(zr) else None, p))
    for zz, pp in parts:
        num = np.real((g if not systems else 1.0) * np.atleast_1d(np.poly(zz)))
        systems.append(control.ss(control.tf(num, np.real(np.poly(pp)))))
    return _series(systems) if systems else _static(g)


def _series(systems):
    return systems[0] if len(systems) == 1 else control.series(*systems)


def _bilinear(num: np.ndarray, den: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray]:
    """Substitute ``s = c (z - 1)/(z + 1)`` in a low-degree ``num/den`` (descending)."""
    m = max(len(num), len(den)) - 1

    def tr(p):
        return np.atleast_1d(sum((a * c ** i * np.poly1d([1.0, -1.0]) ** i * np.poly1d([1.0, 1.0]) ** (m - i)
                                  for i, a in enumerate(p[::-1])), np.poly1d([0.0])).coeffs)

    nz, dz = tr(num), tr(den)
    return nz / dz[0], dz / dz[0]


def _mats(sys):
    k = sys.nstates
    return (np.asarray(sys.A, float).reshape(k, k), np.asarray(sys.B, float).reshape(k),
            np.asarray(sys.C, float).reshape(k), float(np.asarray(sys.D, float).ravel()[0]))


def _realise(pre, filters, direct):
    """State space of ``u -> y`` for ``w = u - r``, ``q_0 = pre(w)``, ``q_l = s**-l q_0`` and
    ``(r, y) = sum m_f F_f(q_{level_f}) + direct * w``; ``filters`` = [(F, level, m)].

    One shared prefilter and one chain of integrators (as in a canonical form), so an
    integer part is never realised twice and no hidden mode sits at the origin.
    """
    Ap, Bp, Cp, Dp = _mats(pre)
    blocks = [(_mats(f), lev, np.asarray(m, float)) for f, lev, m in filters]
    depth = max((lev for _, lev, _ in blocks), default=0)
    n_p = Ap.shape[0]
    n_x = n_p + depth + sum(blk[0].shape[0] for blk, _, _ in blocks)
    A, B, C, D = np.zeros((n_x, n_x)), np.zeros(n_x), np.zeros((2, n_x)), np.asarray(direct, float).copy()
    A[:n_p, :n_p], B[:n_p] = Ap, Bp

    def q(level):  # q_level as (row over the states, coefficient of w)
        row = np.zeros(n_x)
        if level == 0:
            row[:n_p] = Cp
            return row, Dp
        row[n_p + level - 1] = 1.0
        return row, 0.0

    for level in range(1, depth + 1):  # x_level' = q_{level-1}
        A[n_p + level - 1], B[n_p + level - 1] = q(level - 1)
    i = n_p + depth
    for (Af, Bf, Cf, Df), lev, m in blocks:
        k, (row, dw) = Af.shape[0], q(lev)
        A[i:i + k, i:i + k] = Af
        A[i:i + k] += np.outer(Bf, row)
        B[i:i + k] += Bf * dw
        out = Df * row
        out[i:i + k] += Cf
        C += np.outer(m, out)
        D += m * Df * dw
        i += k
    den = 1.0 + D[0]
    if abs(den) < 1e-12:
        raise ModelError("1 + D/T vanishes at infinity: the approximated system is improper")
    return control.ss(A - np.outer(B, C[0]) / den, (B / den)[:, None], (C[1] - D[1] * C[0] / den)[None, :],
                      [[D[1] / den]])


@dataclass(frozen=True, eq=False)
class ApproximateSystem:
    """An integer-order realisation of a fractional system, flagged as an approximation.

    Attributes
    ----------
    system : control.StateSpace
        The realisation, built from small sections.
    approximation : bool
        True when anything was approximated (a fractional order or a delay); False
        for an integer-order, delay-free system (then ``system`` is exact).
    note : str
        What produced it, e.g. ``"Oustaloup N=5 on 1e-3..1e3 rad/s"``.
    method, band, n :
        The approximation's parameters.
    num_terms, den_terms : tuple of (coef, OustaloupApprox)
        ``N ~ sum c_k O_k(s)``, ``D ~ sum d_k O_k(s)``, ``O_k`` approximating ``s**a_k``.
    pade, delay_s :
        ``(num, den)`` of the Pade factor replacing ``exp(-s delay_s)``, or None.
    """

    system: object
    approximation: bool
    note: str
    method: str
    band: tuple[float, float]
    n: int
    num_terms: tuple = ()
    den_terms: tuple = ()
    pade: tuple | None = None
    delay_s: float = 0.0

    def freqresp(self, w_rad_s) -> np.ndarray:
        """Response of :attr:`system` at ``s = j w``."""
        w = np.asarray(w_rad_s, dtype=float)
        return np.asarray(self.system(1j * w.ravel()), dtype=complex).reshape(w.shape)

    def freqresp_product(self, w_rad_s) -> np.ndarray:
        """The same approximation evaluated term by term in product form (a cross-check)."""
        w = np.asarray(w_rad_s, dtype=float)
        num = sum((c * o.freqresp(w) for c, o in self.num_terms), np.zeros(w.shape, complex))
        den = sum((c * o.freqresp(w) for c, o in self.den_terms), np.zeros(w.shape, complex))
        out = num / den
        if self.pade is not None:
            out = out * np.polyval(self.pade[0], 1j * w) / np.polyval(self.pade[1], 1j * w)
        return out


def approximate_tf(G: FractionalTF, w_lo_rad_s: float = 1e-3, w_hi_rad_s: float = 1e3, n: int = 5,
                   method: str = "oustaloup", *, pade_order: int | None = None, b: float = 10.0,
                   d: float = 9.0) -> ApproximateSystem:
    """Integer-order StateSpace approximation of a proper FractionalTF (flagged).

    Every ``s**a`` in N and D becomes ``s**floor(a) * O(s**(a - floor(a)))`` (``O`` the
    Oustaloup or refined filter). With ``T`` the approximation of D's highest term,
    ``G ~ (N/T) / (1 + (D - T)/T)`` is realised like a canonical form, multiplying out
    no polynomial: ``w = u - r`` goes through the inverse of T's fractional filter and
    one chain of integrators; each term ``c s**a`` reads the chain at depth
    ``floor(deg D) - floor(a)`` through its own fractional filter (first-order sections)
    and adds to ``r`` (D's terms) or ``y`` (N's). The result equals ``N_approx/D_approx``
    (:meth:`ApproximateSystem.freqresp_product`), with no hidden mode at the origin.

    Parameters
    ----------
    G : FractionalTF
        Proper, of the form ``N0/D0 exp(-s T)``.
    w_lo_rad_s, w_hi_rad_s, n, method :
        The approximation: ``"oustaloup"`` or ``"refined-oustaloup"`` (``b``, ``d``).
    pade_order : int, optional
        Required when ``G`` has dead time: ``exp(-s T)`` is replaced by
        ``control.pade(T, pade_order)``. Without it a delay raises ModelError.
    """
    if not isinstance(G, FractionalTF):
        raise ModelError(f"approximate_tf needs a FractionalTF, got {type(G).__name__}")
    method = _check_method(method)
    lo, hi = _check_band(w_lo_rad_s, w_hi_rad_s)
    n = _check_n(n)
    G.require_proper("system to approximate")
    N0, D0, delay = G.split_delay()
    pade = None
    if delay > 0:
        if pade_order is None:
            raise ModelError(f"dead time {delay:g} s is not approximated by Oustaloup; pass pade_order "
                             "to replace exp(-s T) by a Pade approximation (control.pade)")
        pn, pd = control.pade(delay, _check_n(pade_order, "pade_order"))
        pade = (tuple(float(x) for x in pn), tuple(float(x) for x in pd))

    def op(order: float) -> OustaloupApprox:  # s**order, integer part floor(order) exact
        return (oustaloup(order, lo, hi, n, integer_part="floor") if method == "oustaloup"
                else refined_oustaloup(order, lo, hi, n, b, d))

    cache: dict[float, OustaloupApprox] = {}
    num_terms = tuple((t.coef, cache.setdefault(t.order, op(t.order))) for t in N0.terms)
    den_terms = tuple((t.coef, cache.setdefault(t.order, op(t.order))) for t in D0.terms)
    c0, lead = den_terms[0]
    if not num_terms:
        sys = _static(0.0)
    else:
        frac = {o.fraction: op(o.fraction) for _, o in num_terms + den_terms}
        g0, z0, p0 = frac[lead.fraction].zpk()
        pre = _ss_roots(1.0 / g0, p0, z0)  # the inverse of the leading term's fractional filter
        filters: dict[tuple[float, int], list[float]] = {}
        direct = [0.0, 0.0]
        for out, terms in ((0, den_terms[1:]), (1, num_terms)):
            for c, o in terms:
                level = lead.integer_order - o.integer_order
                key = (o.fraction, level)
                m = direct if key == (lead.fraction, 0) else filters.setdefault(key, [0.0, 0.0])
                m[out] += c / c0
        sys = _realise(pre, [(_static(1.0) if f == 0.0 else frac[f].state_space(), lev, m)
                             for (f, lev), m in filters.items()], direct)
    if pade is not None:
        sys = control.series(sys, control.ss(control.tf(list(pade[0]), list(pade[1]))))
    fractional = any(not o.is_exact for _, o in num_terms + den_terms)
    label = "Oustaloup" if method == "oustaloup" else f"refined Oustaloup (Xue, b={b:g}, d={d:g})"
    parts = [f"{label} N={n} on {_fmt(lo)}..{_fmt(hi)} rad/s"] if fractional else []
    if pade is not None:
        parts.append(f"Pade order {int(pade_order)} for the {delay:g} s delay")
    note = "; ".join(parts) if parts else "exact: integer-order system, nothing approximated"
    return ApproximateSystem(sys, bool(parts), note, method, (lo, hi), n, num_terms, den_terms, pade, delay)


def approximate_controller(c: FOPID, w_lo_rad_s: float = 1e-3, w_hi_rad_s: float = 1e3, n: int = 5,
                           method: str = "oustaloup", *, b: float = 10.0, d: float = 9.0) -> ApproximateSystem:
    """StateSpace approximation of an FO-PI ``Kp + Ki/s**lam`` (flagged).

    ``s**lam = s**floor(lam) * O(s**frac(lam))`` in ``C = (Kp s**lam + Ki)/s**lam``;
    with classic Oustaloup this is exactly ``Kp + Ki s**-1 O(s**-0.2)`` for
    ``lam = 1.2`` (the integer part exact, the integral action kept). A derivative
    term ``Kd s**mu`` with ``mu > 0`` is improper and raises ModelError.
    """
    if not isinstance(c, FOPID):
        raise ModelError(f"approximate_controller needs an FOPID, got {type(c).__name__}")
    if c.kd != 0.0 and c.mu > 0.0:
        raise ModelError(f"Kd s^{c.mu:g} is improper; approximate_controller realises FO-PI controllers "
                         "(Kd = 0): add a derivative filter first")
    res = approximate_tf(c.tf(), w_lo_rad_s, w_hi_rad_s, n, method, b=b, d=d)
    return dataclasses.replace(res, note=f"{res.note} (controller {c})")


def band_error(approx, alpha, w_rad_s, kind: str = "rel") -> float:
    """Largest error of ``approx.freqresp`` against the exact ``(j w)**alpha`` on ``w_rad_s``.

    ``(j w)**alpha = w**alpha exp(j alpha pi/2)`` (principal branch).

    ``approx`` is anything with ``freqresp(w_rad_s)`` (OustaloupApprox, ApproximateSystem);
    ``kind``: ``"rel"`` ``max |H/E - 1|`` (default), ``"mag_db"`` ``max |20 log10 |H/E||``
    or ``"phase_deg"`` ``max |arg(H/E)|`` in degrees.
    """
    a = _real(alpha)
    w = np.asarray(w_rad_s, dtype=float)
    if w.size == 0 or np.any(~np.isfinite(w)) or np.any(w <= 0):
        raise ModelError("w_rad_s must be a non-empty array of finite frequencies > 0")
    ratio = approx.freqresp(w) / (w ** a * np.exp(1j * a * np.pi / 2))
    if kind == "rel":
        return float(np.max(np.abs(ratio - 1)))
    if kind == "mag_db":
        return float(np.max(np.abs(20 * np.log10(np.abs(ratio)))))
    if kind == "phase_deg":
        return float(np.max(np.abs(np.degrees(np.angle(ratio)))))
    raise ModelError(f"kind must be 'rel', 'mag_db' or 'phase_deg', got {kind!r}")


__all__ = ["OustaloupApprox", "ApproximateSystem", "oustaloup", "refined_oustaloup", "approximate_tf",
           "approximate_controller", "band_error"]
