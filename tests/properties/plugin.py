"""pytest plugin (``-p tests.properties.plugin``): collect each property's outcome, wall time and
tally into the JSON file named by ``PROPERTIES_JSON`` (the xdist controller writes it)."""

from __future__ import annotations

import json
import os

_ROWS: dict[str, dict] = {}


def pytest_runtest_logreport(report):
    row = _ROWS.setdefault(report.nodeid, {"nodeid": report.nodeid, "outcome": "passed", "wall_s": 0.0})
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


def pytest_sessionfinish(session):
    path = os.environ.get("PROPERTIES_JSON")
    if path and not hasattr(session.config, "workerinput"):
        with open(path, "w") as f:
            json.dump(sorted(_ROWS.values(), key=lambda r: r["nodeid"]), f, indent=1)
