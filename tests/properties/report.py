"""Run the property tests and write ``results/benchmarks/properties.md`` from that run.

    python -m tests.properties.report [--profile ci|long] [--workers 2] [--out PATH] [--fresh] [--only EXPR]
                                      [--shards N]

Each property's row is kept as it finishes (``results/benchmarks/properties_<profile>.jsonl``, keyed by the
profile and the git trees of autotune/ and tests/): run the same command again after an interruption and
the properties already finished on the same code are not run again (``--fresh`` runs them all); the table
is written from every row of that code. ``--only EXPR`` (pytest's ``-k``) runs the properties it selects
(e.g. those that failed, after their fix) and takes every other row from the log's latest run of it, on
whatever code it ran: the ``code`` column names each row's commit. ``--shards N`` splits each property's count
into N runs with the distinct hypothesis seeds 1000 .. 1000 + N - 1, one after another, each row kept as its run
ends (an hours-long property interrupted loses one shard, not the whole run); the table sums the shards.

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


def code_key(profile: str) -> str:
    """The profile and the git trees of autotune/ and tests/ (a working tree with changes there: no key)."""
    def git(*a):
        return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    if git("status", "--porcelain", "--", "autotune", "tests"):
        return ""
    return f"{profile}:{git('rev-parse', 'HEAD:autotune')}:{git('rev-parse', 'HEAD:tests')}"


SEED_BASE = 1000  # shard i of a sharded run draws with hypothesis seed SEED_BASE + i


def _rows(log: Path) -> list[dict]:
    out = []
    for line in log.read_text().splitlines() if log.exists() else []:
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:  # a line cut by the interruption
            continue
    return out


def _slot(r: dict) -> tuple:
    """A row's place: the property, and its shard of a sharded run."""
    return r["nodeid"], r.get("shards", 1), r.get("shard", 0)


def finished_rows(log: Path, key: str) -> list[dict]:
    """Rows of properties (or shards) finished on the same code (the last row of each, failures left out: they
    run again), from the JSON-lines log."""
    if not key:
        return []
    rows = {_slot(r): r for r in _rows(log) if r.get("key") == key}
    return [r for r in rows.values() if r.get("outcome") != "failed"]  # a failure is run again


def latest_rows(log: Path) -> list[dict]:
    """Each property's latest run in the log, on any code: its last row, and with it the other shards of the
    same sharded run (same code and shard count)."""
    rows = _rows(log)
    last = {r["nodeid"]: r for r in rows}
    keep = {}
    for r in rows:
        t = last[r["nodeid"]]
        if r.get("key") == t.get("key") and r.get("shards", 1) == t.get("shards", 1) and (
                "shards" in t or r is t):
            keep[_slot(r)] = r
    return list(keep.values())


def merged(rows: list[dict]) -> list[dict]:
    """One row per property: the shards of a sharded run summed (examples, filtered, excluded, wall), failed if
    any shard failed, and the shards run / planned with their seeds."""
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["nodeid"], []).append(r)
    out = []
    for nodeid, rs in sorted(by.items()):
        if len(rs) == 1 and "shards" not in rs[0]:
            out.append(rs[0])
            continue
        m = dict(rs[-1])
        m["examples"] = sum(r.get("examples", 0) for r in rs)
        m["filtered"] = sum(r.get("filtered", 0) for r in rs)
        m["wall_s"] = sum(r["wall_s"] for r in rs)
        exc: dict = {}
        for r in rs:
            for k, v in (r.get("excluded") or {}).items():
                exc[k] = exc.get(k, 0) + v
        m["excluded"] = exc
        failed = [r for r in rs if r["outcome"] == "failed"]
        m["failures"] = len(failed)
        m["outcome"] = "failed" if failed else rs[-1]["outcome"]
        if failed:
            m["longrepr"] = failed[-1].get("longrepr", "")
        seeds = sorted(r.get("seed") for r in rs)
        m["shards_run"] = f"{len(rs)}/{rs[-1].get('shards', 1)} (seeds {', '.join(map(str, seeds))})"
        out.append(m)
    return out


def run(profile: str, workers: int, log: Path, fresh: bool = False,
        only: str | None = None, shards: int = 1) -> tuple[list[dict], float, int, int]:
    """Run the selected properties (``shards`` > 1: each as that many runs of its count / shards examples with
    the seeds SEED_BASE + i, one pytest run per shard, so an interruption loses at most one shard's work)."""
    key = code_key(profile)
    done = [] if fresh else finished_rows(log, key)
    done = [r for r in done if r.get("shards", 1) == shards]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip() if key else "uncommitted"
    if done:
        print(f"resuming: {len(done)} properties (or shards) already finished on this code (--fresh runs them "
              "again)", flush=True)
    rows, codes, wall = [], [], 0.0
    for i in range(shards):
        with tempfile.TemporaryDirectory() as tmp:
            js = Path(tmp) / "rows.json"
            env = dict(os.environ, HYPOTHESIS_PROFILE=profile, PROPERTIES_JSON=str(js), MPLBACKEND="Agg",
                       PROPERTIES_JSONL=str(log) if key else "", PROPERTIES_KEY=key, PROPERTIES_COMMIT=commit)
            cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "tests.properties.plugin",
                   "tests/properties"] + (["-n", str(workers)] if workers > 1 else []) + (["-k", only] if only else [])
            if shards > 1:
                env.update(PROPERTIES_SHARDS=str(shards), PROPERTIES_SHARD=str(i), PROPERTIES_SEED=str(SEED_BASE + i))
                cmd += [f"--hypothesis-seed={SEED_BASE + i}"]
                print(f"shard {i + 1} of {shards} (seed {SEED_BASE + i})", flush=True)
            cmd += [arg for r in done if r.get("shard", 0) == i for arg in ("--deselect", r["nodeid"])]
            t0 = time.perf_counter()
            code = subprocess.call(cmd, cwd=ROOT, env=env)
            wall += time.perf_counter() - t0
            got = json.loads(js.read_text()) if js.exists() else []
        if code == 5 and any(r.get("shard", 0) == i for r in done):  # all finished before: nothing collected is no failure
            code = 0
        codes.append(code)
        for r in got:
            r.setdefault("commit", commit)
        seen = {_slot(r) for r in got}
        rows += got + [r for r in done if r.get("shard", 0) == i and _slot(r) not in seen]
    if only:  # the properties not selected: the log's latest run of each, on whatever code it ran
        seen = {r["nodeid"] for r in rows}
        rows += [r for r in latest_rows(log) if r["nodeid"] not in seen]
    code = next((c for c in codes if c != 0), 0)
    return merged(rows), wall, code, len(done)


def table(rows: list[dict], profile: str, wall: float, code: int, workers: int, resumed: int = 0) -> str:
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Property tests and fuzzing (tests/properties)",
        "",
        f"Run {now} · profile `{profile}` · `pytest -n {workers}` · Python {platform.python_version()} · "
        f"{platform.machine()} · wall {wall:.0f} s"
        + (f" (this run; {resumed} properties finished by earlier runs on the same code, their rows kept)" if resumed else "")
        + f" · pytest exit {code}. Produced by "
        "`python -m tests.properties.report` from that run.",
        "",
        "| property | profile | code | examples run | filtered | excluded (known class) | failures | outcome | wall (s) |",
        "|---|---|---|---:|---:|---:|---:|---|---:|",
    ]
    commits: dict = {}
    for r in rows:
        commits[r.get("commit", "-")] = commits.get(r.get("commit", "-"), 0) + 1
    if len(commits) > 1:
        lines[3:3] = [f"Rows from runs on {len(commits)} commits (column code): "
                      + ", ".join(f"{c} ({n} properties)" for c, n in commits.items())
                      + "; a property re-run after a fix is on the later one.", ""]
    known = {}
    for r in rows:
        name = r["nodeid"].split("::")[-1]
        module = r["nodeid"].split("/")[-1].split("::")[0]
        exc = r.get("excluded") or {}
        for k, v in exc.items():
            known[k] = known.get(k, 0) + v
        fails = r.get("failures", 1 if r["outcome"] == "failed" else 0)
        lines.append(f"| `{module}::{name}` | {r.get('profile', profile)} | {r.get('commit', '-')} | "
                     f"{r.get('examples', '-')}" + (f" in shards {r['shards_run']}" if "shards_run" in r else "")
                     + " | "
                     f"{r.get('filtered', '-')} | {sum(exc.values()) if exc else 0} | {fails} | {r['outcome']} | "
                     f"{r['wall_s']:.1f} |")
    if known:
        lines += ["", "Excluded examples by class (a method's stated fallback: the caller takes another path, e.g. the "
                      "certified peak's to the dense reference):", ""]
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
    ap.add_argument("--fresh", action="store_true", help="run every property, even those finished on this code")
    ap.add_argument("--only", metavar="EXPR", default=None,
                    help="run the properties pytest -k EXPR selects; the others' rows from the log's latest run")
    ap.add_argument("--shards", type=int, default=1,
                    help="split each property's count into this many runs with distinct seeds (each kept as it ends)")
    a = ap.parse_args(argv)
    if a.shards < 1:
        ap.error(f"--shards must be >= 1, got {a.shards}")
    log = ROOT / "results" / "benchmarks" / f"properties_{a.profile}.jsonl"
    log.parent.mkdir(parents=True, exist_ok=True)
    rows, wall, code, resumed = run(a.profile, a.workers, log, a.fresh, a.only, a.shards)
    text = table(rows, a.profile, wall, code, a.workers, resumed)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(text)
    print(text)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
