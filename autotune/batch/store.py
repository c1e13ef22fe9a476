"""A batch run directory: ``results.sqlite`` (one row per job key) and ``meta.json``.

Only the coordinating process writes. ``results.sqlite`` is in WAL mode with every insert committed on
its own (``INSERT OR IGNORE``: a job stored twice, e.g. one Dask ran twice, is one row), so a killed run
keeps every job that finished. ``meta.json`` ties the directory to one study (its content hash); opening
it for another study is a :class:`RunDirError`.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import sqlite3
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

from autotune.errors import AutotuneError

META_SCHEMA = "autotune.batch-run/1"
_PACKAGES = ("autotune", "numpy", "scipy", "nlopt", "joblib", "dask", "distributed", "pandas", "pyarrow",
             "threadpoolctl", "tqdm")


class RunDirError(AutotuneError, ValueError):
    """A run directory cannot be used for this study (another study's results, unreadable meta.json ...)."""


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def package_versions() -> dict:
    out = {"python": sys.version.split()[0]}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_commit() -> str | None:
    """The commit of the source tree autotune runs from (None outside a git checkout)."""
    here = Path(__file__).resolve().parent
    try:
        r = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() or None if r.returncode == 0 else None


def _write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, path)


class Store:
    """The results of one study in ``out_dir``; open with :meth:`open`."""

    def __init__(self, out_dir: Path, conn: sqlite3.Connection, meta: dict):
        self.out_dir = out_dir
        self.conn = conn
        self.meta = meta
        self._lock = None

    def lock(self) -> None:
        """Hold the directory for this process (one coordinator per run directory; released when the
        process ends, however it ends); RunDirError when another process holds it."""
        import fcntl

        fh = open(self.out_dir / ".lock", "a+")  # noqa: SIM115 - held until close()
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            who = fh.read().strip() or "?"
            fh.close()
            raise RunDirError(f"{self.out_dir}: another batch process ({who}) is running in this directory; wait "
                              "for it to finish or use another --out") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}\n")
        fh.flush()
        self._lock = fh

    @classmethod
    def open(cls, out_dir, study, info: dict | None = None) -> "Store":
        """Create or reopen the run directory of ``study``; RunDirError if it belongs to another study.

        ``study``: what the directory's jobs come from, with ``name``, ``path``, ``content_hash`` and ``describe()``
        (what meta.json records of it): a :class:`autotune.batch.Study`, or a solver comparison
        (:mod:`autotune.compare`)."""
        out = Path(out_dir)
        if out.exists() and not out.is_dir():
            raise RunDirError(f"{out}: exists and is not a directory")
        meta_path = out / "meta.json"
        if meta_path.exists():
            try:
                meta = json.loads(meta_path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise RunDirError(f"{meta_path}: unreadable ({exc}); not a batch run directory") from None
            if not isinstance(meta, dict) or meta.get("schema") != META_SCHEMA:
                raise RunDirError(f"{meta_path}: not an autotune batch run (schema {META_SCHEMA!r} expected)")
            if meta.get("study_hash") != study.content_hash:
                raise RunDirError(
                    f"{out}: holds the results of another study ({meta.get('study_name')!r} from "
                    f"{meta.get('study_path')}, content hash {str(meta.get('study_hash'))[:12]}); this study "
                    f"{study.name!r} has hash {study.content_hash[:12]}: use another --out directory")
        else:
            if (out / "results.sqlite").exists():
                raise RunDirError(f"{out}: has results.sqlite but no meta.json; not resumable (use another --out)")
            out.mkdir(parents=True, exist_ok=True)
            meta = {"schema": META_SCHEMA, "study_name": study.name, "study_path": str(study.path),
                    "study_hash": study.content_hash, **study.describe(), "created_utc": utc_now(), "runs": []}
            _write_json_atomic(meta_path, meta)
        conn = sqlite3.connect(str(out / "results.sqlite"), isolation_level=None, timeout=30.0)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=NORMAL")
        conn.execute("CREATE TABLE IF NOT EXISTS results (key TEXT PRIMARY KEY, kind TEXT NOT NULL, "
                     "case_id INTEGER, strategy TEXT NOT NULL, status TEXT NOT NULL, row TEXT NOT NULL, "
                     "stored_utc TEXT NOT NULL)")
        store = cls(out, conn, meta)
        if info is not None:
            store.begin_run(info)
        return store

    @classmethod
    def open_locked(cls, out_dir, study, info: dict) -> "Store":
        """:meth:`open`, :meth:`lock` (closed again when another process holds the directory) and
        :meth:`begin_run` with ``info``: how a run starts."""
        store = cls.open(out_dir, study)
        try:
            store.lock()
        except BaseException:
            store.close()
            raise
        store.begin_run(info)
        return store

    # -- meta.json ---------------------------------------------------------------------------------------
    def begin_run(self, info: dict) -> None:
        run = {"started_utc": utc_now(), "command_line": list(sys.argv), "versions": package_versions(),
               "git_commit": git_commit(), **info, "_t0": time.time()}
        self.meta.setdefault("runs", []).append(run)
        self.meta["versions"] = run["versions"]
        self.meta["git_commit"] = run["git_commit"]
        self.save_meta()

    def end_run(self, **fields) -> None:
        run = self.meta["runs"][-1]
        run.update(fields)
        run["finished_utc"] = utc_now()
        run["wall_s"] = round(time.time() - run.get("_t0", time.time()), 3)
        self.save_meta()

    def save_meta(self) -> None:
        clean = dict(self.meta)
        clean["runs"] = [{k: v for k, v in r.items() if not k.startswith("_")} for r in self.meta.get("runs", [])]
        _write_json_atomic(self.out_dir / "meta.json", clean)

    # -- results -----------------------------------------------------------------------------------------
    def put(self, key: str, kind: str, case_id: int | None, strategy: str, status: str, row: dict) -> bool:
        """Store one finished job; False if its key was already stored (the first one stays)."""
        cur = self.conn.execute(
            "INSERT OR IGNORE INTO results (key, kind, case_id, strategy, status, row, stored_utc) "
            "VALUES (?, ?, ?, ?, ?, ?, ?)",
            (key, kind, case_id, strategy, status, json.dumps(row, allow_nan=True, default=str), utc_now()))
        return cur.rowcount == 1

    def keys(self) -> set[str]:
        return {k for (k,) in self.conn.execute("SELECT key FROM results")}

    def get(self, key: str) -> dict | None:
        r = self.conn.execute("SELECT status, row FROM results WHERE key = ?", (key,)).fetchone()
        if r is None:
            return None
        return {"status": r[0], **json.loads(r[1])}

    def rows(self, kind: str = "case") -> list[dict]:
        return [json.loads(r) for (r,) in self.conn.execute(
            "SELECT row FROM results WHERE kind = ? ORDER BY case_id, strategy", (kind,))]

    def count(self, kind: str | None = None) -> int:
        if kind is None:
            return self.conn.execute("SELECT COUNT(*) FROM results").fetchone()[0]
        return self.conn.execute("SELECT COUNT(*) FROM results WHERE kind = ?", (kind,)).fetchone()[0]

    def close(self) -> None:
        try:
            self.conn.close()
        except sqlite3.Error:
            pass
        if self._lock is not None:
            self._lock.close()  # releases the flock
            self._lock = None
