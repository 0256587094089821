"""The result store of a sweep folder: one JSON file per run key, written atomically as each
result arrives (DIR/runs/<key>.json), and the table built from them (DIR/results.parquet).

A file appears whole or not at all (written beside, fsynced, renamed), and a key is one
file, so an interrupted sweep loses nothing it had received and a re-run never counts a run
twice.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import pandas as pd

from sim.sweep.keys import RunTask, canonical

TABLE = "results.parquet"


def write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


class ResultStore:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.runs = folder / "runs"

    def path(self, key: str) -> Path:
        return self.runs / f"{key}.json"

    def has(self, key: str) -> bool:
        return self.path(key).exists()

    def put(self, key: str, code: str, task: RunTask, record: dict) -> None:
        body = {"key": key, "code_version": code, "inputs": task.inputs(), **record}
        write_atomic(self.path(key), (canonical(body) + "\n").encode())

    def get(self, key: str) -> dict:
        return json.loads(self.path(key).read_text())

    def table(self, keyed: list[tuple[str, RunTask]],
              metrics: list[str] | None = None) -> pd.DataFrame:
        """One row per run of `keyed` that has a result: its labels (every input that
        varies, the resolved gains), status and reason, wall time and metrics."""
        rows = []
        for key, task in keyed:
            if not self.has(key):
                continue
            r = self.get(key)
            kept = r["metrics"] if metrics is None else {
                k: v for k, v in r["metrics"].items() if k in metrics}
            rows.append({"key": key, **task.labels, "status": r["status"],
                         "reason": r["reason"], "wall_s": r["wall_s"], "worker": r["worker"],
                         "code_version": r["code_version"],
                         **{k: v for k, v in kept.items() if k not in task.labels}})
        return pd.DataFrame(rows)

    def write_table(self, table: pd.DataFrame) -> Path:
        path = self.folder / TABLE
        fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=f".{TABLE}.", suffix=".tmp")
        os.close(fd)
        table.to_parquet(tmp, index=False)
        os.replace(tmp, path)
        return path
