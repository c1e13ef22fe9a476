"""cvxpy adapter: sequential convex programming (SCP) on the frequency grid, a convex surrogate.

For a FIXED order lam the loop ``L(jw) = (Kp + Ki w^-lam e^{-j lam pi/2}) G(jw)`` is affine in
(Kp, Ki), so ``z = 1 + L`` is affine too (Hast, Astrom, Bernhardsson & Boyd, "PID design by
convex-concave optimization", ECC 2013; Karimi et al.'s frequency-domain data-driven designs).
Each SCP iteration, at the current (Kp_k, Ki_k), solves one conic program (``cvxpy``, DPP
parameters, compiled once per solve):

* **Robustness** ``|1 + L(jw)| >= r`` on the frequency grid is non-convex (a reverse-convex
  set). It is replaced by its linearisation ``Re(conj(z_k) z) / |z_k| >= r``: since ``|z|`` is
  convex, ``Re(conj(z_k) z)/|z_k| <= |z|``, so the linear set is an *inner* approximation and
  every surrogate-feasible point meets the grid condition. Radii, per frequency: ``1/Ms``
  everywhere (exactly the Ms condition on the grid); ``2 sin(phi/2)`` (on the unit circle this
  is exactly PM >= phi) where the iterate's ``|L_k|`` is within a factor 1.3 of 1; and
  ``1 - 10^(-A/20)`` (keeps a negative-real-axis crossing with |L| < 1 below 10^(-A/20): the
  gain-*increase* side of the GM) where ``L_k`` is near the negative real axis with |L_k| < 1.
  The bands are located at the iterate, so the PM/GM parts are a local model (not an inner
  approximation) once the crossover moves: the exact check decides. The circle applied at
  every frequency (``r = max(...)``) is an inner approximation but far too conservative (PM 45
  deg would mean Ms <= 1.31: 61 % worse ISE on a 1/(s+1)^3 test). Where the iterate is already
  inside its circle, the subproblem only asks |1 + L| not to shrink there. The decrease side
  of a "both ways" GM, the delay margin and everything between grid points: exact check only.
* **Objective** ISE (setpoint: ``|S|^2 / w^2``, load: ``|G S|^2 / w^2``, trapezoidal in log w
  plus the low-frequency tail ``~w^(2 lam - 2)``) is majorised by the convex-concave procedure:
  ``1/|z|^2 <= 1/|z_k|^2 * (|z_k| / Re(conj(z_k) z))^2``, a convex upper bound tight at the
  iterate (as ``sum (sqrt(a_w) s_w)^2`` with ``s_w >= inv_pos(ell_w)``). Other response metrics use the ISE of the same input as a
  proxy; with no response metric in the objective, the Hast-Astrom-Boyd proxy "maximise Ki".
* **Effort** ``u_peak_setpoint <= U``: u(0+) = Kp for a unit setpoint step, so ``Kp <= U`` is the
  convex part.
* **The rest** is exact: a step is accepted only if the exact ``problem.f`` decreases and every
  exact ``problem.g <= 0`` (a box trust region in the unit box shrinks otherwise). When an exact
  constraint rejects a step, its finite-difference linearisation at the iterate (a cutting
  plane, re-anchored at each new iterate with the exact value, secant-corrected so that it
  excludes the rejected trial: ``u_peak`` is a max of two humps, u(0+) = Kp and a later
  integral-driven peak, so it has a kink) joins the subproblem.
* **Grid**: the subproblem uses every k-th frequency of ``extras["frequency"]`` (at most
  ``_MAX_FREQ`` = 200, ~22 per decade on the default 600-point grid; the answers agree with the
  full grid to 8 digits on the seed problems, at about half the time).

lam (FO-PI) is searched outside: a 9-point grid over its bounds, then a golden-section
refinement (to 0.02 in lam) between the neighbours of the best grid value, one warm-started
SCP per lam (screening runs are capped and loose), then the best lam is polished at
``Options.xtol_rel``; the best point the exact ``problem.g`` accepts is returned. Statuses:
SUCCESS = the surrogate is stationary or the trust region collapsed (step below tolerance);
budgets as such; FAILURE / INFEASIBLE when every lam's first subproblem failed / was infeasible. ``exact_formulation = False``: the tuner certifies.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from autotune.solvers.base import (
    Counted,
    Options,
    PlainProblem,
    Solver,
    SolverResult,
    Status,
)

#: cvxpy conic solvers that take the second-order / power cones this surrogate needs
METHODS = ("CLARABEL", "SCS", "ECOS")

_FEAS = 1e-9          # the feasibility tolerance of Counted.best
_R_MIN = 1e-3         # |1 + L| stays at least this far from -1 even without margin constraints
_LAM_GRID = 9
_BAND = 1.3           # the PM circle applies where 1/_BAND <= |L_k| <= _BAND (the gain-crossover band)
_MAX_FREQ = 200       # the subproblem uses every k-th grid frequency, at most this many (~22/decade here)
_LAM_TOL = 2e-2        # golden-section stop: the bracket on lam (physical units)
_GRID_XTOL = 1e-3      # SCP step tolerances while screening lam: the grid, the golden section
_SCREEN_XTOL = 1e-4    # (the best lam is then polished at Options.xtol_rel)
_GRID_CAP, _GOLDEN_CAP = 12, 20   # subproblems per screening run (the polish has no cap)
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
_PROXY_CHANNEL = {"setpoint": "setpoint", "load": "load"}


class _SubproblemError(Exception):
    def __init__(self, kind: str, detail: str):
        super().__init__(detail)
        self.kind = kind   # "infeasible" or "failure"


def _radii(constraints) -> tuple[float, float, float]:
    """Circle radii around -1 from the loop constraints: (everywhere: Ms, PM circle, GM circle)."""
    r_ms, r_pm, r_gm = _R_MIN, 0.0, 0.0
    for metric, op, bound, _ in constraints:
        if metric == "ms" and op == "<=" and bound > 0:
            r_ms = max(r_ms, 1.0 / bound)
        elif metric == "pm_deg" and op == ">=" and bound > 0:
            r_pm = max(r_pm, 2.0 * math.sin(math.radians(min(bound, 180.0)) / 2.0))
        elif metric == "gm_db" and op == ">=" and bound > 0:
            r_gm = max(r_gm, 1.0 - 10.0 ** (-bound / 20.0))
    return min(r_ms, 0.999), min(r_pm, 0.999), min(r_gm, 0.999)


def _objective_weights(terms) -> list[tuple[str, float]]:
    """(channel, weight) of the ISE surrogate: setpoint -> |S|^2/w^2, load -> |G S|^2/w^2."""
    out = []
    for metric, weight in terms:
        channel = metric.rsplit("_", 1)[-1]
        if channel in _PROXY_CHANNEL and metric not in ("u_peak_setpoint", "u_peak_load") and weight > 0:
            out.append((channel, float(weight)))
    return out


class _Surrogate:
    """One cvxpy problem in the unit-box gains v = (u_kp, u_ki), parameterised by the iterate (DPP)."""

    def __init__(self, cp, method: str, n_freq: int, n_cuts: int, kp_max_u: float | None, ise: bool,
                 pinned: tuple[int, ...] = ()):
        self.cp, self.method = cp, method
        v = cp.Variable(2)
        self.v = v
        self.c0 = cp.Parameter(n_freq)
        self.C = cp.Parameter((n_freq, 2))
        self.rmin = cp.Parameter(n_freq)
        self.weights = cp.Parameter(n_freq, nonneg=True)   # sqrt of the ISE contributions at the iterate
        self.center = cp.Parameter(2)
        self.delta = cp.Parameter(nonneg=True)
        self.cut_a = cp.Parameter((n_cuts, 2))
        self.cut_b = cp.Parameter(n_cuts)
        ell = cp.Variable(n_freq)        # Re(conj(z_k) z(v)) / |z_k|^2: 1 at the iterate
        cons = [ell == self.c0 + self.C @ v, ell >= self.rmin, v >= 0.0, v <= 1.0,
                cp.abs(v - self.center) <= self.delta, self.cut_a @ v <= self.cut_b]
        if kp_max_u is not None:
            cons.append(v[0] <= kp_max_u)
        for j in pinned:   # a fixed gain: its coordinate stays 0
            cons.append(v[j] == 0.0)
        if ise:   # sum a_w / ell_w^2 as sum (sqrt(a_w) s_w)^2 with s_w >= 1/ell_w (one small cone each)
            s = cp.Variable(n_freq)
            cons.append(cp.inv_pos(ell) <= s)
            objective = cp.Minimize(cp.sum_squares(cp.multiply(self.weights, s)))
        else:   # Hast-Astrom-Boyd: maximise the integral gain
            objective = cp.Minimize(-v[1])
        self.prob = cp.Problem(objective, cons)

    def solve(self) -> np.ndarray:
        cp = self.cp
        kwargs = {"warm_start": True}
        if self.method == "SCS":
            kwargs.update(eps_abs=1e-6, eps_rel=1e-6, max_iters=20000)
        try:
            with warnings.catch_warnings():   # "solution may be inaccurate": judged below by the status
                warnings.simplefilter("ignore", UserWarning)
                self.prob.solve(solver=self.method, **kwargs)
        except (cp.error.SolverError, ValueError, ArithmeticError) as exc:
            raise _SubproblemError("failure", f"{self.method}: {exc}") from exc
        st = self.prob.status
        if st in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            raise _SubproblemError("infeasible", f"{self.method}: subproblem {st}")
        if st not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.v.value is None:
            raise _SubproblemError("failure", f"{self.method}: subproblem {st}")
        v = np.clip(np.asarray(self.v.value, float), 0.0, 1.0)
        v[v < 1e-7] = 0.0
        v[v > 1.0 - 1e-7] = 1.0
        return v


class CvxpySCP(Solver):
    """SCP for PI / FO-PI on the plant's frequency response (a convex surrogate; see the module doc)."""

    library = "cvxpy"
    capabilities = frozenset({"local", "constraints"})
    exact_formulation = False

    def __init__(self, method: str):
        if method not in METHODS:
            raise ValueError(f"cvxpy conic solver must be one of {METHODS}, got {method!r}")
        self.method = method
        self.name = f"cvxpy:{method}"

    def available(self) -> bool:
        try:
            import cvxpy
        except ImportError:
            return False
        return self.method in cvxpy.installed_solvers()

    # ------------------------------------------------------------------ solve
    def solve(self, problem: PlainProblem, x0, options: Options | None = None) -> SolverResult:
        import cvxpy as cp

        options = options or Options()
        c = Counted(problem, options)
        x0 = np.clip(np.asarray(x0, float), problem.lb, problem.ub)
        try:
            run = _Run(self, cp, problem, c, options)
        except (KeyError, TypeError, ValueError) as exc:
            return SolverResult(x0, np.nan, Status.FAILURE, c.nfev, c.elapsed,
                                f"cvxpy SCP needs compile_problem's extras for a PI/FO-PI problem: {exc}",
                                "bad-extras")
        return run.execute(x0)


class _Run:
    """The state of one ``solve``: the spec, the surrogate, the exact evaluations, the lam search."""

    def __init__(self, solver: CvxpySCP, cp, problem: PlainProblem, c: Counted, options: Options):
        spec, freq = problem.extras["spec"], problem.extras["frequency"]
        names = tuple(spec["names"])
        fixed = dict(spec["fixed"])
        if set(names) - {"kp", "ki", "lam"} or any(k not in names and k not in fixed for k in ("kp", "ki")):
            raise ValueError(f"parameters {names}: only kp, ki (and lam) are handled")
        self.solver, self.cp, self.p, self.c, self.o = solver, cp, problem, c, options
        self.names = names
        # a gain fixed by equal bounds is not a variable of the plain problem: its unit coordinate in the
        # surrogate is pinned to 0 and its physical value is the fixed one (span 0)
        self.ikp = names.index("kp") if "kp" in names else None
        self.iki = names.index("ki") if "ki" in names else None
        self.ilam = names.index("lam") if "lam" in names else None
        self.lo, self.hi = np.asarray(spec["lo"], float), np.asarray(spec["hi"], float)
        self.span = self.hi - self.lo
        self.lam_fixed = float(fixed.get("lam", 1.0))

        def gain_box(name, i):
            return (float(fixed[name]), 0.0) if i is None else (float(self.lo[i]), float(self.span[i]))

        (self.kp_lo, self.kp_span), (self.ki_lo, self.ki_span) = gain_box("kp", self.ikp), gain_box("ki", self.iki)
        pinned = tuple(j for j, i in enumerate((self.ikp, self.iki)) if i is None)
        w, G = np.asarray(freq["w_rad_s"], float), np.asarray(freq["G_jw"], complex)
        keep = np.unique(np.r_[np.arange(0, len(w), max(1, math.ceil(len(w) / _MAX_FREQ))), len(w) - 1])
        self.w, self.G = w[keep], G[keep]
        self.r_ms, self.r_pm, self.r_gm = _radii(spec["constraints"])
        self.r = max(self.r_ms, self.r_pm, self.r_gm)
        self.channels = _objective_weights(spec["objective_terms"])
        backoff = float(spec.get("backoff", 0.0))   # the compiled g aims inside by backoff * scale
        kp_max = min((b - 2 * backoff * sc for m, op, b, sc in spec["constraints"]
                      if m == "u_peak_setpoint" and op == "<="), default=None)
        kp_max_u = None
        if kp_max is not None and self.kp_span > 0:
            kp_max_u = float(np.clip((kp_max - self.kp_lo) / self.kp_span, 0.0, 1.0))
        self.n_cuts = problem.n_constraints
        self.sur = _Surrogate(cp, solver.method, len(self.w), max(self.n_cuts, 1), kp_max_u, bool(self.channels),
                              pinned)
        # trapezoidal weights in ln w for int f dw = int f w dln(w)
        lw = np.log(self.w)
        tw = np.zeros_like(lw)
        tw[1:] += np.diff(lw) / 2
        tw[:-1] += np.diff(lw) / 2
        self.q = tw / self.w          # times |.|^2 gives int |.|^2 / w^2 dw
        self.iterations = 0
        self.log: list[str] = []

    # ---------------------------------------------------------------- helpers
    def full(self, v: np.ndarray, lam_u: float | None) -> np.ndarray:
        x = np.zeros(self.p.n)
        if self.ikp is not None:
            x[self.ikp] = v[0]
        if self.iki is not None:
            x[self.iki] = v[1]
        if self.ilam is not None:
            x[self.ilam] = lam_u
        return np.clip(x, self.p.lb, self.p.ub)

    def lam_of(self, lam_u: float | None) -> float:
        return self.lam_fixed if self.ilam is None else float(self.lo[self.ilam] + lam_u * self.span[self.ilam])

    def fg(self, x) -> tuple[float, np.ndarray]:
        return self.c.f(x), np.asarray(self.c.g(x), float)

    @staticmethod
    def violation(g: np.ndarray) -> float:
        return float(np.sum(np.maximum(g, 0.0)))

    def set_iterate(self, v: np.ndarray, lam: float, g: np.ndarray, cuts: dict, delta: float):
        """Linearise |1 + L| at v (unit-box gains) for this lam; anchor the cutting planes at v."""
        kp = self.kp_lo + v[0] * self.kp_span
        ki = self.ki_lo + v[1] * self.ki_span
        A = self.G                                                     # dL/dKp
        B = self.w ** (-lam) * np.exp(-0.5j * lam * math.pi) * self.G   # dL/dKi
        zk = 1.0 + kp * A + ki * B
        zc = 1.0 + self.kp_lo * A + self.ki_lo * B                      # z at v = 0
        a2 = np.abs(zk) ** 2
        self.sur.c0.value = np.real(np.conj(zk) * zc) / a2
        self.sur.C.value = np.column_stack([np.real(np.conj(zk) * A * self.kp_span) / a2,
                                            np.real(np.conj(zk) * B * self.ki_span) / a2])
        # where the iterate is already inside the circle (a start the exact g accepts may be: the
        # circle is conservative), ask only that |1 + L| does not shrink there: v_k stays feasible
        L = zk - 1.0
        # the Ms circle everywhere; the PM circle near the gain crossover, the GM circle near the
        # negative real axis (|arg(-L_k)| <= atan(1/2), |L_k| < 1), both located at the iterate
        mag = np.abs(L)
        r = np.full(len(self.w), self.r_ms)
        near_wc = (mag >= 1.0 / _BAND) & (mag <= _BAND)
        near_axis = (L.real < 0) & (np.abs(L.imag) <= 0.5 * np.abs(L.real)) & (mag < 1.0)
        r = np.where(near_wc, np.maximum(r, self.r_pm), r)
        r = np.where(near_axis, np.maximum(r, self.r_gm), r)
        self.sur.rmin.value = np.minimum(r, np.abs(zk)) / np.abs(zk)
        if self.channels:
            wts = np.zeros_like(self.w)
            tail = 1.0 / (self.w[0] * (2 * lam - 1)) if lam > 0.5 + 1e-3 else 1e3 / self.w[0]
            for channel, weight in self.channels:
                h = np.ones_like(self.w) if channel == "setpoint" else np.abs(self.G) ** 2
                term = self.q * h
                term[0] += tail * h[0]
                wts += weight * term
            wts = wts / a2                    # the grid ISE contributions at the iterate
            self.sur.weights.value = np.sqrt(wts / max(float(np.sum(wts)), 1e-300))
        else:
            self.sur.weights.value = np.zeros_like(self.w)
        self.sur.center.value = v
        self.sur.delta.value = delta
        a = np.zeros((max(self.n_cuts, 1), 2))
        b = np.ones(max(self.n_cuts, 1))
        for i, grad in cuts.items():           # g_i(v) + grad (v' - v) <= 0
            a[i] = grad
            b[i] = float(grad @ v - g[i])
        self.sur.cut_a.value, self.sur.cut_b.value = a, b

    def jacobian(self, v: np.ndarray, lam_u, g0: np.ndarray) -> np.ndarray:
        """Forward differences of the exact g in the two gains (stepping inward at the bounds)."""
        jac = np.zeros((len(g0), 2))
        for j in range(2):
            h = 1e-4 * max(abs(v[j]), 1e-2)
            vj = v.copy()
            if vj[j] + h > 1.0:
                h = -h
            vj[j] += h
            jac[:, j] = (self.fg(self.full(vj, lam_u))[1] - g0) / h
        return jac

    # ------------------------------------------------------------------- SCP
    def scp(self, v0: np.ndarray, lam_u, xtol: float, max_iter: int | None = None
            ) -> tuple[np.ndarray, float, bool, Status, int, str]:
        """SCP over (Kp, Ki) at fixed lam from v0: (v, f, feasible, status, iterations, detail).

        ``max_iter`` caps the subproblems of a screening run (status MAX_EVALUATIONS for that run)."""
        lam = self.lam_of(lam_u)
        xtol = max(xtol, 1e-12)
        v = np.clip(np.asarray(v0, float), 0.0, 1.0)
        f, g = self.fg(self.full(v, lam_u))
        feas = bool(np.all(g <= _FEAS))
        delta = 0.25
        cuts: dict[int, np.ndarray] = {}
        refreshed: set[int] = set()
        it = 0
        while True:
            budget = self.c.out_of_budget()
            if budget is not None:
                return v, f, feas, budget, it, "budget"
            if max_iter is not None and it >= max_iter:
                return v, f, feas, Status.MAX_EVALUATIONS, it, "screening cap"
            self.set_iterate(v, lam, g, cuts, delta)
            it += 1
            self.iterations += 1
            try:
                vt = self.sur.solve()
            except _SubproblemError as exc:
                if it == 1 and not cuts:
                    status = Status.INFEASIBLE if exc.kind == "infeasible" else Status.FAILURE
                    return v, f, feas, status, it, str(exc)
                cuts.clear()      # a cut may have emptied the set: drop them and shrink
                delta *= 0.25
                if delta < xtol:   # the conic solver, not convergence, ended this run
                    return v, f, feas, Status.FAILURE, it, str(exc)
                continue
            step = float(np.max(np.abs(vt - v)))
            tol = xtol * max(float(np.max(np.abs(v))), 1e-2)
            if step <= tol:
                return v, f, feas, Status.SUCCESS if feas else Status.INFEASIBLE, it, "stationary surrogate"
            ft, gt = self.fg(self.full(vt, lam_u))
            feas_t = bool(np.all(gt <= _FEAS))
            if feas:
                ok = feas_t and ft < f
            else:
                ok = self.violation(gt) < self.violation(g)
            if ok:
                small = abs(f - ft) <= self.o.ftol_rel * max(abs(f), 1e-300) and step <= 10 * tol
                v, f, g, feas = vt, ft, gt, feas_t
                refreshed.clear()
                if step >= 0.9 * delta:
                    delta = min(2.0 * delta, 1.0)
                if small:
                    return v, f, feas, Status.SUCCESS, it, "objective and step below tolerance"
                continue
            bad = [i for i in range(len(gt)) if gt[i] > _FEAS] if feas else []
            if bad:
                fresh = [i for i in bad if i not in refreshed]
                if fresh:
                    jac = self.jacobian(v, lam_u, g)
                    for i in fresh:
                        if np.all(np.isfinite(jac[i])):
                            cuts[i] = jac[i]
                        refreshed.add(i)
                d = vt - v
                for i in bad:   # secant (Broyden) correction: the cut must exclude the rejected trial
                    grad = cuts.get(i, np.zeros(2))
                    miss = gt[i] - g[i] - float(grad @ d)
                    if miss > 0 and math.isfinite(miss):
                        cuts[i] = grad + miss * d / float(d @ d)
                if not fresh:
                    delta = 0.5 * step
                    if delta < tol:
                        return v, f, feas, Status.SUCCESS, it, "trust region collapsed on the exact constraints"
                continue
            delta = 0.25 * step
            if delta < tol:
                return v, f, feas, Status.SUCCESS if feas else Status.INFEASIBLE, it, "trust region collapsed"

    def feasible_start(self, v: np.ndarray, lam_u) -> np.ndarray:
        """v, or v with both gains halved until the exact g accepts it (small gains: wide margins)."""
        for _ in range(8):
            _, g = self.fg(self.full(v, lam_u))
            if np.all(g <= _FEAS) or self.c.out_of_budget():
                return v
            v = v * 0.5
        return v

    # -------------------------------------------------------------- lam search
    def execute(self, x0: np.ndarray) -> SolverResult:
        v0 = np.array([0.0 if i is None else x0[i] for i in (self.ikp, self.iki)])
        runs: dict[float, tuple] = {}
        best: list = [None]   # (key, v, lam_u, f, status)

        def run(lam_u, start, xtol=_SCREEN_XTOL, again=False, cap=None):
            if lam_u in runs and not again:
                return runs[lam_u]
            r = self.scp(self.feasible_start(start, lam_u), lam_u, xtol, cap)
            runs[lam_u] = r
            v, f, feas, status, it, why = r
            self.log.append(f"lam={self.lam_of(lam_u):.6g}: f={f:.7g} feasible={feas} {status.value} "
                            f"({it} subproblems; {why})")
            key = (not feas, f)
            if best[0] is None or key < best[0][0]:
                best[0] = (key, v, lam_u, f, status)
            return r

        def nearest_start(lam_u):
            good = [(abs(k - lam_u), r[0]) for k, r in runs.items() if r[2] and r[1] < 1e2]
            return min(good, key=lambda t: t[0])[1] if good else v0

        budget = None
        if self.ilam is None:
            run(None, v0, self.o.xtol_rel)
        else:
            grid = list(np.linspace(0.0, 1.0, _LAM_GRID))
            u_lam0 = float(x0[self.ilam])
            for lu in sorted(grid, key=lambda t: abs(t - u_lam0)):   # outward from the start's lam
                run(float(lu), nearest_start(lu), _GRID_XTOL, cap=_GRID_CAP)
                budget = self.c.out_of_budget()
                if budget:
                    break
            if budget is None and best[0] is not None:
                budget = self.golden(run, nearest_start, grid, best)
            if budget is None and best[0] is not None:   # polish the best lam at the requested tolerance
                lu = best[0][2]
                run(lu, best[0][1], self.o.xtol_rel, again=True)
                if best[0][2] == lu:   # the polished run decides the status of that lam
                    r = runs[lu]
                    best[0] = (best[0][0], best[0][1], lu, best[0][3], r[3] if r[2] else best[0][4])
        _, v, lam_u, f, status = best[0]
        x = self.full(v, lam_u)
        firsts = [r[3] for r in runs.values()]
        if all(s in (Status.FAILURE, Status.INFEASIBLE) for s in firsts) and all(r[4] <= 1 for r in runs.values()):
            overall = firsts[0]
        else:
            overall = budget or self.c.out_of_budget() or status
        x, f, why = self.c.settle(x, f)
        msg = (f"SCP iterations: {self.iterations}; radii Ms/PM/GM = {self.r_ms:.4g}/{self.r_pm:.4g}/{self.r_gm:.4g}; "
               + "; ".join(self.log[-12:]) + (f"; {why}" if why else ""))
        return SolverResult(x, float(f), overall, self.c.nfev, self.c.elapsed, msg, f"scp:{overall.value}")

    def golden(self, run, nearest_start, grid, best) -> Status | None:
        """Golden-section refinement of lam between the neighbours of the best grid value."""
        lu_best = best[0][2]
        j = int(np.argmin([abs(t - lu_best) for t in grid]))
        a, b = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]

        def phi(lu):
            r = run(lu, nearest_start(lu), cap=_GOLDEN_CAP)
            return r[1] if r[2] else math.inf

        x1, x2 = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        f1, f2 = phi(x1), phi(x2)
        lam_tol = _LAM_TOL
        while (b - a) * self.span[self.ilam] > lam_tol:
            budget = self.c.out_of_budget()
            if budget:
                return budget
            if f1 <= f2:
                b, x2, f2 = x2, x1, f1
                x1 = b - _GOLDEN * (b - a)
                f1 = phi(x1)
            else:
                a, x1, f1 = x1, x2, f2
                x2 = a + _GOLDEN * (b - a)
                f2 = phi(x2)
        return None


def make(method: str) -> CvxpySCP:
    return CvxpySCP(method)


__all__ = ["METHODS", "CvxpySCP", "make"]
