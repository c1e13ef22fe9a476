"""casadi + ipopt adapter: a smooth surrogate of the tuning problem, solved by an interior-point method.

``casadi:ipopt`` does not see the plain problem's f and g as black boxes where a smooth
formula exists; it rebuilds them in casadi from the structured data that
``compile_problem`` puts in ``problem.extras`` (the plant's exact frequency response on a
600-point log grid, the plant's quasi-polynomial terms, the specification by metric name).
It is a **surrogate** (``exact_formulation = False``); the tuner certifies whatever it
returns with the exact analysis. What is a surrogate, and what is not:

* objective ``ise_setpoint`` / ``ise_load``: ISE = (1/pi) int_0^inf |E(jw)|^2 dw with
  E = 1/(jw (1 + C G)) (setpoint) or G/(jw (1 + C G)) (load), by the trapezoid rule in
  x = log w on the grid (weights times w), plus power-law tails below the first and above
  the last grid frequency (slopes from the two end points of the grid). Surrogate: a
  quadrature, not the adaptive Parseval integral of the certificate (~1e-4 relative).
  Any other objective metric: the exact search-fidelity ``problem.f`` through a callback.
* ``pm_deg >= phi``: the gain-crossover frequency is an extra decision variable
  (``log w_c``, bounded to the grid) with the equality ``log |L(j w_c)|^2 = 0`` and the
  inequality ``180 + arg L(j w_c) >= phi``; G(j w_c) is evaluated symbolically from the
  plant's terms ``sum c (jw)^a e^{-j w tau}`` (exact), and arg G is unwrapped against the
  grid's unwrapped phase (so atan2 never wraps). Surrogate: it follows one crossover (the
  one of smallest PM at the start); the certificate takes the minimum over all of them.
* ``gm_db >= A`` (both ways, gain changes in [1/A, A] tolerated): on every grid frequency,
  L(jw) stays outside the disk whose diameter is the real segment [-A, -1/A]. The Nyquist
  curve then never crosses that segment, so no gain k in [1/A, A] puts -1 on k L: this
  implies GM >= A upward and downward. **Conservative** (it also forbids passing near the
  segment without crossing it) and enforced on the grid only; the certificate decides.
* ``ms <= M``: |1 + L(jw)| >= 1/M on the grid (exact on the grid points, not in between).
* closed-loop stability (g[0]), ``u_peak_*`` and every other metric without a smooth
  formula: the exact search-fidelity ``problem.g`` (already scaled, ``<= 0`` met, index
  1 + position in spec["constraints"]; the rows after those, e.g. "objective finite", too) through a ``casadi.Callback`` whose Jacobian is by
  central differences of half-width ``FD_STEP`` = 1e-4 in the unit box, one-sided at a bound
  (a deliberate smoothing step, see ``FD_STEP``; casadi's own ``enable_fd`` would step
  outside the box at a bound and use tiny steps that see the kinks of u_peak).
  These evaluations are counted (``nfev``) and the best feasible point seen is kept.

Every smooth constraint aims inside by the tuner's backoff (``spec["backoff"]`` times the
constraint's scale), as the plain problem does. ipopt runs with a limited-memory Hessian
(the callbacks have first derivatives only), from x0, with bounds [0, 1] on u,
``max_iter = options.max_evals // (2 n + 2)`` (an iteration costs about that many exact evaluations: the budget holds
approximately) and ``max_cpu_time = options.max_time_s``.
"""

from __future__ import annotations

import math

import numpy as np

from autotune.solvers.base import (
    Counted,
    Options,
    PlainProblem,
    Solver,
    SolverResult,
    Status,
)

_STATUS = {
    "Solve_Succeeded": Status.SUCCESS,
    "Solved_To_Acceptable_Level": Status.SUCCESS,
    "Maximum_Iterations_Exceeded": Status.MAX_EVALUATIONS,
    "Maximum_CpuTime_Exceeded": Status.MAX_TIME,
    "Maximum_WallTime_Exceeded": Status.MAX_TIME,
    "Infeasible_Problem_Detected": Status.INFEASIBLE,
}

#: half-width of the central differences of the exact callbacks, in the unit box: a smoothing step.
#: The exact time-domain metrics are not smooth at small scales (u_peak is a max over time samples,
#: whose arg max jumps); with steps of ~1e-7 ipopt sees gradients jumping by a few % and never
#: converges (878 iterations to the 30 s limit on dc_motor_table1); with 1e-4 it converges in ~40.
FD_STEP = 1e-4

#: GM (both ways): L(jw) stays outside an ellipse whose major axis is the segment [-A, -1/A] and whose
#: minor semi-axis is GM_LENS times the major one (1.0 would be the disk on that diameter: simpler,
#: but 5 % worse ISE on a dead-time plant where GM binds; 0.1 costs ~0.1 %), checked on a grid
#: GM_REFINE times denser than the 600-point one (exact G from the plant).
GM_LENS = 0.1
GM_REFINE = 2

#: constraints with a smooth casadi formula (anything else goes through the exact callback)
_SMOOTH = {("pm_deg", ">="), ("gm_db", ">="), ("ms", "<=")}
_ISE = ("ise_setpoint", "ise_load")


def _central_jacobian(fun, x: np.ndarray, lb: np.ndarray, ub: np.ndarray, h: float = FD_STEP) -> np.ndarray:
    """Central differences over [x - h, x + h] clipped to the box (one-sided at a bound)."""
    cols = []
    for i in range(x.size):
        a, b = x.copy(), x.copy()
        a[i], b[i] = max(x[i] - h, lb[i]), min(x[i] + h, ub[i])
        cols.append((np.atleast_1d(fun(b)) - np.atleast_1d(fun(a))) / (b[i] - a[i]))
    return np.column_stack(cols)


def _exact_callback(ca, name: str, fun, n: int, m: int, lb, ub):
    """A casadi Function R^n -> R^m calling ``fun`` (numpy), with a central-difference Jacobian."""

    class _Jac(ca.Callback):
        def __init__(self, jname, opts):
            ca.Callback.__init__(self)
            self.construct(jname, opts)

        def get_n_in(self):
            return 2

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(n, 1) if i == 0 else ca.Sparsity.dense(m, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(m, n)

        def eval(self, arg):
            x = np.asarray(arg[0], float).ravel()
            return [ca.DM(_central_jacobian(fun, x, lb, ub))]

    class _Exact(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self._refs = []
            self.construct(name, {})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(n, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(m, 1)

        def eval(self, arg):
            x = np.asarray(arg[0], float).ravel()
            return [ca.DM(np.atleast_1d(fun(x)).astype(float))]

        def has_jacobian(self):
            return True

        def get_jacobian(self, jname, inames, onames, opts):
            j = _Jac(jname, opts)
            self._refs.append(j)  # casadi does not own Python callbacks: keep them alive
            return j

    return _Exact()


class CasadiIpopt(Solver):
    name = "casadi:ipopt"
    library = "casadi"
    capabilities = frozenset({"local", "constraints", "gradients"})
    exact_formulation = False

    def solve(self, problem: PlainProblem, x0, options: Options = Options()) -> SolverResult:
        import casadi as ca

        c = Counted(problem, options)
        x0 = np.clip(np.asarray(x0, float), problem.lb, problem.ub)
        try:
            spec = problem.extras["spec"]
            freq = problem.extras["frequency"]
            plant = _PlainPlant(**problem.extras["plant"])
        except (KeyError, AttributeError) as exc:
            return SolverResult(x0, math.nan, Status.FAILURE, 0, c.elapsed,
                                f"casadi:ipopt needs the structured extras of compile_problem ({exc!r})", "no extras")
        n = problem.n
        names = tuple(spec["names"])
        lo, hi = np.asarray(spec["lo"], float), np.asarray(spec["hi"], float)
        span = np.where(hi > lo, hi - lo, 1.0)
        backoff = float(spec.get("backoff", 0.0))
        w = np.asarray(freq["w_rad_s"], float)
        G = np.asarray(freq["G_jw"], complex)
        xg = np.log(w)

        u = ca.MX.sym("u", n)
        par = dict(spec["fixed"])
        for i, nm in enumerate(names):
            par[nm] = lo[i] + u[i] * span[i]
        kp, ki, lam = par.get("kp", 0.0), par.get("ki", 0.0), par.get("lam", 1.0)
        kd, mu = par.get("kd", 0.0), par.get("mu", 1.0)

        def controller(wv):
            """Re and Im of C(jw) = Kp + Ki w^-lam e^{-j lam pi/2} + Kd w^mu e^{j mu pi/2}."""
            a = ki * wv ** (-lam)
            re = kp + a * ca.cos(lam * np.pi / 2)
            im = -a * ca.sin(lam * np.pi / 2)
            if "kd" in par:
                b = kd * wv ** mu
                re, im = re + b * ca.cos(mu * np.pi / 2), im + b * ca.sin(mu * np.pi / 2)
            return re, im

        # ---- the loop on the grid: C symbolic, G exact numbers -----------------------------
        Lr, Li = _loop(controller, ca.DM(w), G)
        gm_grid = None
        one_plus_L2 = (1 + Lr) ** 2 + Li ** 2

        # ---- objective ----------------------------------------------------------------------
        terms = tuple(spec["objective_terms"])
        callbacks = []  # keep references alive for the whole solve
        smooth_objective = bool(terms) and all(mt in _ISE for mt, _ in terms)
        if smooth_objective:
            dx = np.diff(xg)
            tw = np.zeros_like(w)
            tw[:-1] += dx / 2
            tw[1:] += dx / 2
            obj = 0
            for metric, weight in terms:
                num2 = ca.DM(np.abs(G) ** 2) if metric == "ise_load" else 1.0
                integrand = num2 / (ca.DM(w ** 2) * one_plus_L2)          # |E(jw)|^2
                body = ca.dot(ca.DM(tw * w), integrand)                   # int f dw = int f w dx
                lf = ca.log(integrand)
                p_lo = (lf[1] - lf[0]) / (xg[1] - xg[0])                  # f ~ w^p below w[0]
                p_hi = (lf[-1] - lf[-2]) / (xg[-1] - xg[-2])              # f ~ w^p above w[-1]
                tail_lo = integrand[0] * w[0] / ca.fmax(p_lo + 1, 0.05)
                tail_hi = integrand[-1] * w[-1] / ca.fmax(-(p_hi + 1), 0.05)
                obj = obj + weight * (body + tail_lo + tail_hi) / np.pi
        else:
            fcb = _exact_callback(ca, "exact_f", lambda x: c.f(x), n, 1, problem.lb, problem.ub)
            callbacks.append(fcb)
            obj = fcb(u)

        # ---- constraints ----------------------------------------------------------------------
        cons = spec["constraints"]
        exact_idx = [0] + [1 + i for i, (mt, op, _b, _s) in enumerate(cons) if (mt, op) not in _SMOOTH]
        exact_idx += list(range(1 + len(cons), problem.n_constraints))  # e.g. "objective finite": exact only
        gcb = _exact_callback(ca, "exact_g", lambda x: c.g(x)[exact_idx], n, len(exact_idx),
                              problem.lb, problem.ub)
        callbacks.append(gcb)
        g_list, g_lb, g_ub = [gcb(u)], [-np.inf] * len(exact_idx), [0.0] * len(exact_idx)
        descr = ["exact g" + str(exact_idx)]

        extra_vars, extra_x0, extra_lb, extra_ub = [], [], [], []
        for metric, op, bound, scale in cons:
            if (metric, op) not in _SMOOTH:
                continue
            aim = backoff * scale
            if metric == "gm_db":
                A = 10.0 ** ((bound + aim) / 20.0)
                if A <= 1.0:   # a GM spec of <= 0 dB asks nothing beyond stability
                    continue
                if gm_grid is None:  # a denser grid, so that the curve cannot step over the thin lens
                    wd = np.geomspace(w[0], w[-1], GM_REFINE * len(w))
                    gm_grid = (wd, *_loop(controller, ca.DM(wd), np.asarray(plant.freqresp(wd), complex)))
                wd, lr_d, li_d = gm_grid
                cen, a = -(A + 1 / A) / 2, (A - 1 / A) / 2
                b = GM_LENS * a
                g_list.append(1.0 - ((lr_d - cen) / a) ** 2 - (li_d / b) ** 2)   # <= 0: outside the lens
                g_lb += [-np.inf] * len(wd)
                g_ub += [0.0] * len(wd)
                descr.append(f"gm lens x{len(wd)}")
            elif metric == "ms":
                r2 = (1.0 / max(bound - aim, 1e-6)) ** 2
                g_list.append(r2 - one_plus_L2)
                g_lb += [-np.inf] * len(w)
                g_ub += [0.0] * len(w)
                descr.append(f"ms x{len(w)}")
            elif metric == "pm_deg":
                t = ca.MX.sym(f"logwc{len(extra_vars)}")
                wc = ca.exp(t)
                cr, ci = controller(wc)
                gr, gi = _plant_at(ca, plant, wc)
                lr, li = cr * gr - ci * gi, cr * gi + ci * gr
                phi_ref = ca.interpolant("phase_ref", "linear", [xg], np.unwrap(np.angle(G)))
                pr = phi_ref(t)
                rr, ri = gr * ca.cos(pr) + gi * ca.sin(pr), gi * ca.cos(pr) - gr * ca.sin(pr)
                arg_g = pr + ca.atan2(ri, rr)
                arg_c = ca.atan2(ci, cr)
                pm = 180.0 + (arg_c + arg_g) * 180.0 / np.pi
                g_list += [ca.log(lr ** 2 + li ** 2), (bound + aim - pm) / scale]
                g_lb += [0.0, -np.inf]
                g_ub += [0.0, 0.0]
                descr.append("pm (crossover equality + phase)")
                extra_vars.append(t)
                extra_x0.append(_initial_crossover(x0, names, lo, span, spec["fixed"], w, G))
                extra_lb.append(xg[0])
                extra_ub.append(xg[-1])

        z = ca.vertcat(u, *extra_vars)
        nlp = {"x": z, "f": obj, "g": ca.vertcat(*g_list)}
        ipopt = {
            # the budget is of exact evaluations; an iteration costs about 2 n + 2 of them (the central-difference
            # Jacobian and the step), so the iteration limit follows (ipopt cannot be stopped from a callback
            # without printing its traceback)
            "print_level": 0, "sb": "yes", "max_iter": int(max(options.max_evals // (2 * n + 2), 1)),
            "max_cpu_time": float(options.max_time_s), "hessian_approximation": "limited-memory",
            "tol": 1e-9, "constr_viol_tol": 1e-10, "acceptable_tol": 1e-6, "acceptable_constr_viol_tol": 1e-8,
            "mu_strategy": "adaptive",
        }
        try:
            solver = ca.nlpsol("autotune_ipopt", "ipopt", nlp,
                               {"ipopt": ipopt, "print_time": False, "error_on_fail": False})
            sol = solver(x0=np.concatenate([x0, extra_x0]), lbx=np.concatenate([problem.lb, extra_lb]),
                         ubx=np.concatenate([problem.ub, extra_ub]), lbg=np.array(g_lb, float),
                         ubg=np.array(g_ub, float))
            stats = solver.stats()
        except RuntimeError as exc:
            x, fun, why = c.settle(c.best[1] if c.best else x0, c.best[0] if c.best else math.nan)
            return SolverResult(x, fun, Status.FAILURE, c.nfev, c.elapsed,
                                f"casadi/ipopt raised: {exc}" + (f"; {why}" if why else ""), "exception")
        native = str(stats.get("return_status", ""))
        iters = int(stats.get("iter_count", -1))
        status = _STATUS.get(native, Status.FAILURE)
        x = np.clip(np.asarray(sol["x"], float).ravel()[:n], problem.lb, problem.ub)
        surrogate = float(sol["f"])
        x, fun, why = c.settle(x, c.f(x))
        msg = (f"ipopt {native} after {iters} iterations; surrogate objective {surrogate:.8g}; "
               f"constraints: {', '.join(descr)}" + (f"; {why}" if why else ""))
        return SolverResult(x, float(fun), status, c.nfev, c.elapsed, msg, native)


def _loop(controller, wv, G):
    """Re and Im of L = C G on a numeric grid: C symbolic, G exact numbers."""
    import casadi as ca

    Gr, Gi = ca.DM(G.real), ca.DM(G.imag)
    Cr, Ci = controller(wv)
    return Cr * Gr - Ci * Gi, Cr * Gi + Ci * Gr


class _PlainPlant:
    """The plant as plain data: ``(coef, order, delay_s)`` terms and an exact frequency response callable."""

    def __init__(self, num_terms, den_terms, freqresp):
        self.num_terms, self.den_terms, self.freqresp = tuple(num_terms), tuple(den_terms), freqresp


def _plant_at(ca, plant, wv):
    """Re and Im of G(j w) = N(jw)/D(jw) from the plant's terms, symbolic in w."""

    def qp(terms):
        re, im = 0, 0
        for coef, order, delay_s in terms:
            mag = coef * (wv ** order if order else 1.0)
            ph = order * np.pi / 2 - wv * delay_s
            re, im = re + mag * ca.cos(ph), im + mag * ca.sin(ph)
        return re, im

    nr, ni = qp(plant.num_terms)
    dr, di = qp(plant.den_terms)
    den = dr ** 2 + di ** 2
    return (nr * dr + ni * di) / den, (ni * dr - nr * di) / den


def _initial_crossover(u0, names, lo, span, fixed, w, G) -> float:
    """log of the grid gain crossover of smallest phase margin at the start point."""
    par = dict(fixed)
    par.update({nm: lo[i] + u0[i] * span[i] for i, nm in enumerate(names)})
    kp, ki, lam = par.get("kp", 0.0), par.get("ki", 0.0), par.get("lam", 1.0)
    C = kp + ki * w ** (-lam) * np.exp(-1j * lam * np.pi / 2)
    if "kd" in par:
        C = C + par["kd"] * w ** par.get("mu", 1.0) * np.exp(1j * par.get("mu", 1.0) * np.pi / 2)
    L = C * G
    lm = np.log(np.abs(L) + 1e-300)
    idx = np.nonzero(np.sign(lm[:-1]) != np.sign(lm[1:]))[0]
    if idx.size == 0:
        return float(np.log(w[np.argmin(np.abs(lm))]))
    xg = np.log(w)
    best, best_pm = None, math.inf
    for i in idx:
        s = lm[i] / (lm[i] - lm[i + 1])
        x = xg[i] + s * (xg[i + 1] - xg[i])
        pm = 180.0 + np.degrees(np.angle(L[i]))
        if pm < best_pm:
            best, best_pm = x, pm
    return float(best)


def make(method: str) -> CasadiIpopt:
    if method != "ipopt":
        raise ValueError(f"casadi method must be 'ipopt', got {method!r}")
    return CasadiIpopt()
