"""Issue 7, class 3: open-loop poles (and zeros) on the imaginary axis.

A factor ``s^2 + w0^2`` of the loop's denominator (an undamped mode, a resonant
controller) used to be counted as a phase crossover with GM ~ 1e-16 (about -300 dB) as
the headline; a zero of N on the axis gave GM ~ 1e16 (+319 dB). L does not exist at a
pole (it is 0 at a zero), and no finite gain k puts a closed-loop pole there. The right
answer is the set of gains ``k > 0`` for which ``k L`` is closed-loop stable; every
reference here is independent of the code under test: ``np.roots`` of ``D + k N`` over a
dense log grid of k (transitions bisected), Routh by hand, Matignon for FO loops, a dense
grid of ``Im L`` for delayed loops. The reference helpers are shared with
``tests/test_axis_poles.py``.

Every case fails on the code before the fix (run on an export of commit 3f262ee): on a
spurious crossover at the pole or zero, a raw numpy ValueError, the pole listed with dead
time, a wrong count (rhp_poles 4 for a double pair on the axis), Ms 1.97e15 for an
infinite one, or (``axis-resonance-bounded-gain``, ``axis-resonance-both-sides``,
``axis-cancelled-mode``) only on the missing note: their numbers were right before;
``axis-static-gain-minus-one`` is a regression guard that passed before.
"""

from __future__ import annotations

import math

import numpy as np

from tests.bad_input_cases import Case, cli_case, problem_file, value_case

# ----- independent references --------------------------------------------------------------


def poly_arrays(L) -> tuple[np.ndarray, np.ndarray]:
    """``(N, D)`` coefficient arrays (highest power first, same length) of a delay-free integer-order L."""
    n0, d0, _ = L.split_delay()
    deg = int(max(n0.degree, d0.degree))

    def arr(q):
        a = np.zeros(deg + 1)
        for t in q.terms:
            a[deg - int(t.order)] += t.coef
        return a

    return arr(n0), arr(d0)


def roots_of(N, D, k) -> np.ndarray:
    return np.roots(np.trim_zeros(np.asarray(D, complex) + k * np.asarray(N, complex), "f"))


def ref_stable(N, D, k, tol=1e-7):
    """np.roots verdict on ``D + k N``: True/False, None when a root is within tol of the axis."""
    r = roots_of(N, D, k)
    if r.size == 0:
        return True
    scale = max(1.0, float(np.max(np.abs(r))))
    if np.min(np.abs(r.real)) < tol * scale:
        return None
    return bool(np.all(r.real < 0))


def _stable_batch(N, D, ks, tol=1e-7) -> list:
    """:func:`ref_stable` at many gains at once: eigenvalues of stacked companion matrices
    (what np.roots computes), or np.roots one by one where the leading coefficient varies."""
    N, D = np.asarray(N, float), np.asarray(D, float)
    lead = np.nonzero(D != 0)[0][0]
    if np.any(N[:lead + 1] != 0):
        return [ref_stable(N, D, k, tol) for k in ks]
    P = D[None, lead:] + np.asarray(ks)[:, None] * N[None, lead:]
    deg = P.shape[1] - 1
    if deg == 0:
        return [True] * len(ks)
    C = np.zeros((len(ks), deg, deg))
    C[:, 0, :] = -P[:, 1:] / P[:, :1]
    C[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
    r = np.linalg.eigvals(C)
    scale = np.maximum(1.0, np.abs(r).max(axis=1))
    marginal = np.abs(r.real).min(axis=1) < tol * scale
    stable = (r.real < 0).all(axis=1)
    return [None if mg else bool(st) for mg, st in zip(marginal, stable)]


def ref_rhp(N, D, k=1.0) -> int:
    return int(np.sum(roots_of(N, D, k).real > 0))


def ref_gain_ranges(N, D, k_lo=1e-4, k_hi=1e4, n=1500):
    """Stable open intervals of k in [k_lo, k_hi] from a dense log grid, transitions bisected.

    Grid points within 1e-7 of marginal are skipped; a transition is bisected on the sign
    of ``max Re`` of the roots of ``D + k N`` (no tolerance). An interval reaching a grid
    end is open there: its end is reported as 0 or inf.
    """
    strict = lambda k: bool(np.max(roots_of(N, D, k).real) < 0)
    ks = np.geomspace(k_lo, k_hi, n)
    pts = [(k, s) for k, s in zip(ks, _stable_batch(N, D, ks)) if s is not None]
    if not pts:  # marginal at every gain (e.g. 1/(s^2 + 1): D + k N even): never asymptotically stable
        return []
    out, start = [], (0.0 if pts[0][1] else None)
    for (ka, sa), (kb, sb) in zip(pts, pts[1:]):
        if sa == sb:
            continue
        a, b = math.log(ka), math.log(kb)
        for _ in range(60):  # bisect on log k
            m = 0.5 * (a + b)
            if strict(math.exp(m)) == sa:
                a = m
            else:
                b = m
        edge = math.exp(0.5 * (a + b))
        if sa:
            out.append((start, edge))
        else:
            start = edge
    if pts[-1][1]:
        out.append((start, math.inf))
    return out


def same_ranges(got, ref, k_lo=1e-4, k_hi=1e4, rtol=1e-6) -> bool:
    """Interval lists agree: ends inside the grid to rtol, ends beyond it both beyond it."""

    def norm(e):
        return 0.0 if e <= 2 * k_lo else (math.inf if e >= k_hi / 2 else e)

    inside = lambda rs: [(norm(a), norm(b)) for a, b in rs if b > 2 * k_lo and a < k_hi / 2]
    got, ref = inside(got), inside(ref)
    if len(got) != len(ref):
        return False
    close = lambda x, y: x == y or (math.isfinite(x) and math.isfinite(y) and abs(x - y) <= rtol * abs(y))
    return all(close(a, c) and close(b, d) for (a, b), (c, d) in zip(got, ref))


def axis_root_at(N, D, k, w=None, rtol=1e-6) -> bool:
    """``D + k N`` (k may be complex) has a root on the imaginary axis (at ``j w`` if given)."""
    r = roots_of(N, D, k)
    scale = max(1.0, float(np.max(np.abs(r))))
    if w is None:
        return bool(np.min(np.abs(r.real)) <= rtol * scale)
    return bool(np.min(np.abs(r - 1j * w)) <= rtol * max(1.0, w))


def grid_phase_crossovers(L, w_max, n=400_000):
    """Phase crossovers of L(jw) (dead time allowed) from a dense linear grid, bisected.

    A sign change of Im L counts only where, after bisection, L is real (|Im L| << |L|),
    finite and negative: at a pole or a zero on the axis Im L changes sign with ``|Im L| ~ |L|``.
    """
    w = np.linspace(w_max / n, w_max, n)
    with np.errstate(all="ignore"):
        im = np.imag(L.freqresp(w))
    out = []
    for i in np.nonzero(np.signbit(im[:-1]) != np.signbit(im[1:]))[0]:
        a, b = w[i], w[i + 1]
        fa = np.imag(L.freqresp(a))
        for _ in range(80):
            m = 0.5 * (a + b)
            fm = np.imag(L.freqresp(m))
            if np.signbit(fm) == np.signbit(fa):
                a, fa = m, fm
            else:
                b = m
        v = complex(L.freqresp(0.5 * (a + b)))
        if np.isfinite(v) and abs(v.imag) <= 1e-6 * abs(v) and v.real < 0:
            out.append(0.5 * (a + b))
    return np.array(out)


def axis_note(notes, what, ws) -> bool:
    """A note names ``what`` (pole/zero) on the imaginary axis at each of ``ws`` (to its 6 digits)."""
    head = f"open-loop {what}(s) on the imaginary axis at w = "
    listed = [float(x) for n in notes if head in n for x in n.split(head)[1].split(" rad/s")[0].split(", ")]
    return bool(listed) and all(any(abs(x - w) <= 1e-5 * w for x in listed) for w in ws)


# ----- the cases ----------------------------------------------------------------------------


def _tf(text):
    from autotune.models import FractionalTF

    return FractionalTF.parse(text)


def _margins_case(id, text, poles_w, *, k_scale=1.0, zeros_w=(), **kw):
    """Margins and the stable gain range of ``k_scale * L`` against the np.roots reference."""

    def run():
        from autotune.analysis.margins import margins
        from autotune.analysis.stability import closed_loop_stability

        L = _tf(text)
        if k_scale != 1.0:
            L = L.series(type(L).gain(k_scale))
        m = margins(L)
        N, D = poly_arrays(L)
        return L, m, closed_loop_stability(L), N, D, ref_gain_ranges(N, D)

    def check(got):
        L, m, v, N, D, ref = got
        assert all(g > 1e-8 for g in m.gm_abs_all), f"spurious phase crossover: {m.gm_abs_all} at {m.phase_crossovers_rad_s}"
        assert all(g < 1e8 for g in m.gm_abs_all), f"spurious phase crossover: {m.gm_abs_all} at {m.phase_crossovers_rad_s}"
        for w in list(poles_w) + list(zeros_w):
            assert all(abs(x / w - 1) > 1e-6 for x in m.phase_crossovers_rad_s), (w, m.phase_crossovers_rad_s)
        if poles_w:
            assert axis_note(m.notes, "pole", poles_w), m.notes
            assert axis_note(v.notes, "pole", poles_w), v.notes
        if zeros_w:
            assert axis_note(m.notes, "zero", zeros_w), m.notes
        for g in m.gm_abs_all:  # scaling L by a reported GM puts a closed-loop pole on the axis
            assert axis_root_at(N, D, g), g
        for p, w in zip(m.pm_deg_all, m.gain_crossovers_rad_s):  # rotating by the PM does too, at w_gc
            assert axis_root_at(N, D, np.exp(-1j * np.deg2rad(p)), w), (p, w)
        s1 = ref_stable(N, D, 1.0)
        assert s1 is not None and v.stable == s1 and v.rhp_poles == ref_rhp(N, D), (v, s1, ref_rhp(N, D))
        from autotune.analysis.margins import stable_gain_ranges  # (new with the fix: checked last)

        ranges = stable_gain_ranges(L)
        assert same_ranges(ranges, ref), f"stable gains {ranges}, np.roots reference {ref}"
        if s1:  # both sides of the stable gain range
            (lo, hi), = [r for r in ranges if r[0] < 1 < r[1]]
            assert math.isclose(10 ** (m.gm_increase_db / 20), hi, rel_tol=1e-9) or (hi == m.gm_increase_db == math.inf)
            assert math.isclose(10 ** (m.gm_decrease_db / 20), lo, rel_tol=1e-9) or (lo == 0 and m.gm_decrease_db == -math.inf)
        return True

    return value_case(id, run, check, **kw)


def _fo_case(id, text, poles_w, ks=(0.01, 0.1, 0.3, 1.0, 3.0, 10.0, 100.0), **kw):
    """FO loop: no spurious crossover; stability and the stable gains of k L against Matignon."""

    def run():
        from autotune.analysis.margins import margins
        from autotune.analysis.stability import characteristic, closed_loop_stability, matignon

        L = _tf(text)
        scaled = [L.series(type(L).gain(k)) for k in ks]
        return (L, margins(L), closed_loop_stability(L),
                [matignon(characteristic(x)) for x in scaled], [closed_loop_stability(x) for x in scaled])

    def check(got):
        L, m, v, mats, verdicts = got
        assert all(g > 1e-8 for g in m.gm_abs_all), f"spurious phase crossover: {m.gm_abs_all} at {m.phase_crossovers_rad_s}"
        assert axis_note(m.notes, "pole", poles_w) and axis_note(v.notes, "pole", poles_w), (m.notes, v.notes)
        from autotune.analysis.margins import stable_gain_ranges  # (new with the fix: checked last)

        ranges = stable_gain_ranges(L)
        for k, mt, vk in zip(ks, mats, verdicts):
            assert vk.stable == mt.stable and vk.rhp_poles == mt.rhp_poles, (k, vk, mt.rhp_poles)
            inside = any(lo < k < hi for lo, hi in ranges)
            assert inside == mt.stable, (k, ranges, mt.stable)
        return True

    return value_case(id, run, check, **kw)


def _delay_case(id, text, poles_w=(), zeros_w=(), **kw):
    """Dead time: phase crossovers equal a dense-grid bracketing that skips poles and zeros of L."""

    def run():
        from autotune.analysis.margins import margins

        L = _tf(text)
        m = margins(L)
        w_stop = float(next(n for n in m.notes if "listed up to" in n).split("listed up to ")[1].split(" rad/s")[0])
        return m, grid_phase_crossovers(L, w_stop)

    def check(got):
        m, ref = got
        wpc = np.array([w for w in m.phase_crossovers_rad_s if w > 0])
        assert wpc.size == ref.size and np.allclose(wpc, ref, rtol=1e-9), (wpc, ref)
        assert all(g > 1e-8 for g in m.gm_abs_all) and all(g < 1e12 for g in m.gm_abs_all), m.gm_abs_all
        if poles_w:
            assert axis_note(m.notes, "pole", poles_w), m.notes
        if zeros_w:
            assert axis_note(m.notes, "zero", zeros_w), m.notes
        return True

    return value_case(id, run, check, **kw)


def _cancelled_mode():
    from autotune.analysis.stability import closed_loop_stability

    # N and D share s^2 + 1: the closed loop keeps the poles +-j (a hidden undamped mode)
    return closed_loop_stability(_tf("(s^2 + 1)/((s^2 + 1)(s + 1))"))


def _double_axis_root():
    from autotune.analysis.stability import closed_loop_stability
    from autotune.models import FractionalTF

    # Q = D + N = (s^2 + 1)^2 (s + 1): no pole in Re s > 0, a double pair on the axis
    return closed_loop_stability(FractionalTF.from_terms([(1, 0)], [(1, 5), (1, 4), (2, 3), (2, 2), (1, 1)]))


def _ms_undamped():
    from autotune.analysis.margins import margins

    return margins(_tf("1/(s^2 + 1)"))  # Q = s^2 + 2: closed-loop poles at +-j sqrt(2), |S| unbounded


def _cli_undamped() -> Case:
    # PI 2 + 1/s on 1/((s^2+4)(s+1)): Q = s^4 + s^3 + 4 s^2 + (4 + 2k) s + k, Routh row s^2: -2k < 0
    def run():
        cli_case("axis-cli-analyze-undamped", ["analyze", problem_file("undamped", "1/((s^2+4)*(s+1))"), "--kp", "2", "--ki", "1",
                                               "--no-metrics"], exit=0,
                 stdout=r"GM\s+nan dB[\s\S]*UNSTABLE: 2 closed-loop[\s\S]*imaginary axis at w = 2 rad/s[\s\S]*"
                        r"none \(unstable for every gain\)").run()

    return Case("axis-cli-analyze-undamped", run)


CASES = [
    # PI 2 + 1/s on an undamped plant: unstable for every k > 0 (Routh), old GM -305 dB
    _margins_case("axis-pi-on-undamped-plant", "(2 s + 1)/(s (s^2 + 4)(s + 1))", [2.0]),
    # k (s+1)/(s (s^2+1)): s^3 + (1+k) s + k has no s^2 term: never stable; old GM -321 dB
    _margins_case("axis-integrator-and-resonance", "(s + 1)/(s (s^2 + 1))", [1.0]),
    _margins_case("axis-plant-alone", "1/((s^2 + 4)(s + 1))", [2.0]),
    # a resonant controller Kp + Kr s/(s^2+9) on 1/(s+1): (1+k)(9+2k) > 9+9k for every k > 0: GM = inf
    _margins_case("axis-resonant-controller-all-gains", "(s^2 + 2 s + 9)/((s^2 + 9)(s + 1))", [3.0]),
    # the same on 1/(s+1)^2: unstable for every gain; old GM -289 dB
    _margins_case("axis-resonant-controller-never", "(s^2 + 2 s + 9)/((s^2 + 9)(s + 1)^2)", [3.0]),
    # stable for 0 < k < 9.2195: GM 19.29 dB, no gain-decrease margin (-inf)
    _margins_case("axis-resonance-bounded-gain", "(s^2 + 0.4 s + 1)/((s^2 + 1)(s + 1)(0.3 s + 1)^2)", [1.0]),
    # integrator and resonance, k in (1.0135, 15.786) for L; x4 puts k = 1 inside: both GM sides finite
    _margins_case("axis-resonance-both-sides", "(s^2 + s + 4)/(s (s^2 + 4)(0.1 s + 1)^2)", [2.0], k_scale=4.0),
    # a double pole pair on the axis: old GM -326 dB
    _margins_case("axis-double-pole", "(2 s + 1)/((s^2 + 1)^2 (s + 1))", [1.0]),
    # double integrator and resonance (PID-like numerator): old GM -324 dB
    _margins_case("axis-double-integrator-resonance", "(s^2 + 2 s + 1)/(s^2 (s^2 + 1))", [1.0]),
    # 1/(s (s^2+27)): Re(N conj D) is identically 0; old: a raw numpy ValueError
    _margins_case("axis-imaginary-loop-no-crash", "1/(s^3 + 27 s)", [math.sqrt(27.0)]),
    # zeros of N on the axis: L passes through 0, old GM +319 dB (a crossover at k = 9e15)
    _margins_case("axis-zero-on-axis", "(s^2 + 1.7)/((s + 1)^3)", [], zeros_w=[math.sqrt(1.7)]),
    _margins_case("axis-two-zeros-on-axis", "(s^2 + 1)(s^2 + 4)/((s + 1)^5)", [], zeros_w=[1.0, 2.0]),
    # fractional plants with an undamped mode: Matignon at several gains
    _fo_case("axis-fo-plant", "1/((s^2 + 4)(s^1.5 + 1))", [2.0]),
    _fo_case("axis-fo-pi-resonant-plant", "(s^0.5 + 0.8)/(s^0.5 (s^2 + 1)(0.5 s^1.5 + 1))", [1.0]),
    # dead time: the sign change of Im L through the pole is not a crossover; old listed w = 2 with GM -282 dB
    _delay_case("axis-delay-pole", "2/((s^2 + 4)(s + 1)) exp(-0.3 s)", poles_w=[2.0]),
    _delay_case("axis-delay-pole-and-zero", "(s + 2)/((s^2 + 9)(s + 1)) exp(-0.05 s)", poles_w=[3.0]),
    # dead time and a zero on the axis: old listed w = 2 with GM 6e16
    _delay_case("axis-delay-zero", "(s^2 + 4)/((s + 1)^3 (s + 3)) exp(-0.5 s)", zeros_w=[2.0]),
    # N and D share s^2 + 1: the closed loop has poles +-j; the verdict names them
    value_case("axis-cancelled-mode", _cancelled_mode,
               lambda v: not v.stable and v.axis_poles and v.rhp_poles == 0
               and any("closed-loop pole(s) on the imaginary axis at w = 1 rad/s" in n for n in v.notes)),
    # a double closed-loop pair on the axis: none in Re s > 0 (old count: 2)
    value_case("axis-double-closed-loop-pair", _double_axis_root,
               lambda v: not v.stable and v.axis_poles and v.rhp_poles == 0),
    # closed-loop poles on the axis: Ms is infinite (old: 1.97e15)
    value_case("axis-ms-closed-loop-pole-on-axis", _ms_undamped,
               lambda m: m.ms == math.inf and abs(m.wms_rad_s - math.sqrt(2)) < 1e-9),
    # a double integrator: Q = s^2 + 1, closed-loop poles +-j, Ms infinite (old: 8.2e15)
    value_case("axis-double-integrator-ms", lambda: __import__("autotune.analysis.margins", fromlist=["margins"])
               .margins(_tf("1/s^2")),
               lambda m: m.ms == math.inf and abs(m.wms_rad_s - 1.0) < 1e-12
               and any("closed-loop pole(s) on the imaginary axis at w = 1 rad/s" in n for n in m.notes)),
    # 1 + L identically 0 (L = -1): no axis search on a zero polynomial, Ms = inf as before (a regression guard:
    # it passed before the fix too)
    value_case("axis-static-gain-minus-one", lambda: __import__("autotune.analysis.margins", fromlist=["margins"])
               .margins(_tf("-(s + 1)/(s + 1)")),
               lambda m: m.ms == math.inf and m.gm_abs == 1.0),
    _cli_undamped(),
]
