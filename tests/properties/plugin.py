"""pytest plugin (``-p tests.properties.plugin``): collect each property's outcome, wall time and
tally into the JSON file named by ``PROPERTIES_JSON`` (the xdist controller writes it), and append each
finished property's row to the JSON-lines file named by ``PROPERTIES_JSONL`` as it finishes (flushed and
synced: an interrupted run keeps every property it finished; ``tests.properties.report`` resumes from it).
A sharded run (``PROPERTIES_SHARDS``) tags each row with its shard and seed."""

from __future__ import annotations

import json
import os

_ROWS: dict[str, dict] = {}
_WORKER = [False]  # an xdist worker: the controller (which sees every report) writes the rows


def pytest_configure(config):
    _WORKER[0] = hasattr(config, "workerinput")


def pytest_runtest_logreport(report):
    row = _ROWS.setdefault(report.nodeid, {"nodeid": report.nodeid, "outcome": "passed", "wall_s": 0.0})
    if os.environ.get("PROPERTIES_SHARDS"):  # one of several runs of the property with distinct seeds
        row.update(shard=int(os.environ["PROPERTIES_SHARD"]), shards=int(os.environ["PROPERTIES_SHARDS"]),
                   seed=int(os.environ["PROPERTIES_SEED"]))
    row["wall_s"] += report.duration
    props = dict(report.user_properties)
    if props:
        row.update(props)
    if hasattr(report, "wasxfail"):
        row["outcome"] = "xfailed" if report.skipped else "xpassed"
        row["reason"] = report.wasxfail
    elif report.failed:
        row["outcome"] = "failed"
        row["longrepr"] = str(report.longrepr)[-3000:]
    elif report.skipped and row["outcome"] == "passed":
        row["outcome"] = "skipped"
    log = os.environ.get("PROPERTIES_JSONL")
    if log and report.when == "teardown" and not _WORKER[0]:  # the row is complete: keep it now, not only at the session's end
        with open(log, "a") as f:
            f.write(json.dumps(dict(row, key=os.environ.get("PROPERTIES_KEY", ""),
                                    commit=os.environ.get("PROPERTIES_COMMIT", "-"))) + "\n")
            f.flush()
            os.fsync(f.fileno())


def pytest_sessionfinish(session):
    path = os.environ.get("PROPERTIES_JSON")
    if path and not hasattr(session.config, "workerinput"):
        with open(path, "w") as f:
            json.dump(sorted(_ROWS.values(), key=lambda r: r["nodeid"]), f, indent=1)
