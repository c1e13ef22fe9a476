"""BLAS threads inside the library calls, and what importing the tune path loads.

- Inside ``evaluate`` and ``tune`` every loaded BLAS runs one thread (small matrices: more threads only
  spin when another core is busy); outside, the caller's setting is untouched, also after an error.
- ``import autotune.tune`` (the tune path) does not load cvxpy, casadi, matplotlib or python-control, and a
  certified tune of the seed problem loads no scipy module.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

threadpoolctl = pytest.importorskip("threadpoolctl")

from autotune.io.problem_file import load_problem_dict  # noqa: E402
from autotune.models import pi  # noqa: E402

PROBLEM = {
    "schema": "autotune.problem/1", "name": "threads",
    "plant": {"expr": "1/(s^2 + 3 s + 1)"},
    "controller": {"family": "pi", "kp": [0.0, 2.0], "ki": [0.1, 2.0]},
    "objective": {"metric": "ise_setpoint"},
    "constraints": [{"metric": "u_peak_setpoint", "op": "<=", "bound": 3.0}],
}


def _blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]


@pytest.fixture
def seen(monkeypatch):
    """The BLAS thread counts seen inside the analysis (recorded at each stability verdict: the exact test's, and
    the search's through 1 + L)."""
    import autotune.evaluation as ev

    out = []
    for name in ("closed_loop_stability", "nyquist_verdict"):
        def spy(*a, _inner=getattr(ev, name), **k):
            out.append(_blas_threads())
            return _inner(*a, **k)

        monkeypatch.setattr(ev, name, spy)
    return out


@pytest.mark.parametrize("outside", [2, 3])
def test_evaluate_runs_one_blas_thread_and_restores(seen, outside):
    from autotune.evaluation import evaluate

    p = load_problem_dict(PROBLEM)
    with threadpoolctl.threadpool_limits(outside, user_api="blas"):
        before = _blas_threads()
        # a BLAS built single-threaded (another package's bundled copy, loaded by earlier tests) stays at 1
        assert before and outside in before and all(n in (outside, 1) for n in before), before
        for fid in ("search", "certify"):
            evaluate(p, pi(1.0, 0.5), fid)
        after = _blas_threads()
    assert seen and all(n == [1] * len(before) for n in seen), seen
    assert after == before


def test_tune_runs_one_blas_thread_and_restores(seen):
    from autotune.tune import tune

    p = load_problem_dict(PROBLEM)
    with threadpoolctl.threadpool_limits(2, user_api="blas"):
        before = _blas_threads()
        r = tune(p, "nlopt:LN_COBYLA")
        after = _blas_threads()
    assert r.feasible
    assert len(seen) > 5 and all(n == [1] * len(before) for n in seen)
    assert after == before


def test_setting_restored_after_an_error(monkeypatch):
    import autotune.evaluation as ev

    def boom(*a, **k):
        raise RuntimeError("inside")

    monkeypatch.setattr(ev, "closed_loop_stability", boom)
    monkeypatch.setattr(ev, "nyquist_verdict", boom)
    p = load_problem_dict(PROBLEM)
    with threadpoolctl.threadpool_limits(2, user_api="blas"):
        before = _blas_threads()
        with pytest.raises(RuntimeError, match="inside"):
            ev.evaluate(p, pi(1.0, 0.5), "search")
        assert _blas_threads() == before


HEAVY = ("cvxpy", "casadi", "matplotlib", "control", "nlopt", "pandas", "dask")


def test_import_tune_loads_no_heavy_library():
    code = ("import sys, autotune.tune; heavy = %r; "
            "print(','.join(m for m in heavy if m in sys.modules))" % (HEAVY,))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"import autotune.tune loaded: {out.stdout.strip()}"


def test_a_certified_tune_of_the_seed_problem_loads_no_scipy():
    """The CLI's imports, then the search, the SBL starts and the certificate of the seed problem for fopi and pi
    need no scipy module at all (scipy.ndimage alone costs ~0.3 s of a fresh process to import: the raster cells
    are numpy's, :mod:`autotune.analysis.raster_cells`; FFTs numpy's, the matrix exponential and gamma functions
    :mod:`autotune.analysis.special`)."""
    code = ("import sys; from autotune.cli import build_parser; "
            "build_parser().parse_args(['tune', 'problems/dc_motor_table1.toml']); "
            "from autotune.io.problem_file import load_problem; from autotune.tune import tune; "
            "import autotune.evaluation; p = load_problem('problems/dc_motor_table1.toml'); "
            "before = sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'); "
            "rs = [tune(p, family=f) for f in ('fopi', 'pi')]; "
            "print(all(r.feasible for r in rs), ','.join(before), "
            "','.join(m for m in sys.modules if m.split('.')[0] == 'scipy'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    feasible, *loaded = out.stdout.split(" ")
    assert feasible == "True"
    assert [x.strip() for x in loaded] == ["", ""], f"scipy modules loaded: {out.stdout.strip()}"
