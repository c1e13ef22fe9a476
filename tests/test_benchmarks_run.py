"""The speed benchmark runs on this code (it is not timed here: the machine is shared and noisy).

``benchmarks.tuning_speed`` monkeypatches the tuner's certificate to time it; when ``_certify`` took a member pool
the benchmark raised TypeError and nothing said so until a session ran ``make bench``. One of its processes
(``--one``) is run here and its answer read: every section present, the seed's certified optima in it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_one_tuning_speed_process_runs_and_finds_the_seed_optima():
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    p = subprocess.run([sys.executable, "-m", "benchmarks.tuning_speed", "--one"], capture_output=True, text=True,
                       env=env, cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert {"per_metric_ms", "certificate_ms", "tunes", "baseline"} <= set(res), sorted(res)
    best = {"fopi": 0.160274, "pi": 0.170606}   # numerics.md golden values (the seed's certified optima)
    for t in res["tunes"]:
        assert t["feasible"], t
        assert abs(t["ise"] / best[t["family"]] - 1) < 1e-5, t
    # the per-evaluation rows, the same-process peer baseline and the target line are measured and written
    from benchmarks.tuning_speed import TARGET_EVAL_MS, table

    pm = res["per_metric_ms"]
    assert pm["peer_eval"] > 2 * pm["search_eval"] > 0 and pm["search_verdict"] > 0, pm
    text = table([res], 1.0)
    assert f"target <= {TARGET_EVAL_MS:g} ms:" in text and "the search's route" in text, text
    assert "peer workflow: one evaluation" in text and "as much" in text, text


def test_the_startup_probe_runs_and_loads_no_scipy(monkeypatch):
    """The CLI start-up probe (fresh processes, as ``autotune tune`` starts) runs on this code, and its table
    reports what it measured: the stages and the count of scipy modules loaded (none)."""
    monkeypatch.chdir(ROOT)
    from benchmarks.tuning_speed import startup, startup_table

    rows = startup(repeats=1)
    assert len(rows) == 1 and rows[0]["scipy_modules"] == 0, rows
    assert 0 < rows[0]["numpy_s"] < rows[0]["wall_s"] and 0 < rows[0]["autotune_s"] < rows[0]["wall_s"]
    table = "\n".join(startup_table(rows))
    assert "| 0 |" in table and "CLI start-up" in table


def test_the_batch_benchmark_runs_its_three_runs_and_compares_them(tmp_path):
    """``benchmarks.batch`` on 2 cases (not timed): the cold runs with 1 and 2 workers give the same table, the
    warm-started run (the tunes alone, the target's batch) ends at the same certified optima (to the tuner's
    tolerance), and the table says so."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    out = tmp_path / "batch.md"
    p = subprocess.run([sys.executable, "-m", "benchmarks.batch", "--cases", "2", "--out", str(out)],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    text = out.read_text()
    assert text.count("| 6 |") == 2   # the cold runs: 2 cases x 3 strategies, all ok
    warm = next(line for line in text.splitlines() if line.startswith("| 2, tunes alone, warm starts |"))
    assert warm.split(" | ")[4] == "4" and " / - |" in warm   # the warm run: 2 cases x {fopi, pi}, no relay
    assert "statuses equal, largest relative difference of a number 0.0e+00" in text
    lo, hi = (float(v) for v in text.split("(warm - cold) / cold from ")[1].split(" (> 0")[0].split(" to "))
    assert -1e-5 <= lo <= hi <= 1e-5, (lo, hi)
    assert "feasibility the same on every case" in text
