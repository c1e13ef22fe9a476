"""Run the property tests and write ``results/benchmarks/properties.md`` from that run.

    python -m tests.properties.report [--profile ci|long] [--workers 2] [--out PATH]

The table has one row per property: profile, examples run (bodies entered, shrinking replays
included), filtered (examples the reference could not judge), excluded (examples of a known open
defect class, by class), failures, and wall time.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run(profile: str, workers: int) -> tuple[list[dict], float, int]:
    with tempfile.TemporaryDirectory() as tmp:
        js = Path(tmp) / "rows.json"
        env = dict(os.environ, HYPOTHESIS_PROFILE=profile, PROPERTIES_JSON=str(js), MPLBACKEND="Agg")
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "tests.properties.plugin",
               "tests/properties"] + (["-n", str(workers)] if workers > 1 else [])
        t0 = time.perf_counter()
        code = subprocess.call(cmd, cwd=ROOT, env=env)
        wall = time.perf_counter() - t0
        rows = json.loads(js.read_text()) if js.exists() else []
    return rows, wall, code


def table(rows: list[dict], profile: str, wall: float, code: int, workers: int) -> str:
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Property tests and fuzzing (tests/properties)",
        "",
        f"Run {now} · profile `{profile}` · `pytest -n {workers}` · Python {platform.python_version()} · "
        f"{platform.machine()} · total wall {wall:.0f} s · pytest exit {code}. Produced by "
        "`python -m tests.properties.report` from that run.",
        "",
        "| property | profile | examples run | filtered | excluded (known class) | failures | outcome | wall (s) |",
        "|---|---|---:|---:|---:|---:|---|---:|",
    ]
    known = {}
    for r in rows:
        name = r["nodeid"].split("::")[-1]
        module = r["nodeid"].split("/")[-1].split("::")[0]
        exc = r.get("excluded") or {}
        for k, v in exc.items():
            known[k] = known.get(k, 0) + v
        fails = 1 if r["outcome"] == "failed" else 0
        lines.append(f"| `{module}::{name}` | {r.get('profile', profile)} | {r.get('examples', '-')} | "
                     f"{r.get('filtered', '-')} | {sum(exc.values()) if exc else 0} | {fails} | {r['outcome']} | "
                     f"{r['wall_s']:.1f} |")
    if known:
        lines += ["", "Excluded examples by class (each class has its own xfail test with the minimal example):", ""]
        lines += [f"- {k}: {v}" for k, v in sorted(known.items())]
    xf = [r for r in rows if r["outcome"] in ("xfailed", "xpassed")]
    if xf:
        lines += ["", "Known-class tests (explicit minimal examples):", ""]
        lines += [f"- `{r['nodeid'].split('::')[-1]}`: {r['outcome']} ({r.get('reason', '')})" for r in xf]
    failed = [r for r in rows if r["outcome"] == "failed"]
    if failed:
        lines += ["", "Failures (last lines of each report):", ""]
        for r in failed:
            tail = "\n".join(r.get("longrepr", "").splitlines()[-12:])
            lines += [f"### {r['nodeid']}", "", "```", tail, "```", ""]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default=os.environ.get("HYPOTHESIS_PROFILE", "ci"), choices=("ci", "long", "dev"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "results" / "benchmarks" / "properties.md"))
    a = ap.parse_args(argv)
    rows, wall, code = run(a.profile, a.workers)
    text = table(rows, a.profile, wall, code, a.workers)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(text)
    print(text)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
