"""The jobs database: one SQLite file (WAL mode) that the server reads and every worker writes its own
progress into; rows become the API's job objects here."""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY, kind TEXT NOT NULL, status TEXT NOT NULL, progress REAL NOT NULL DEFAULT 0,
    stage TEXT, error TEXT, result TEXT, params TEXT, verdict TEXT, created REAL NOT NULL, updated REAL NOT NULL
)"""


def connect(db: Path) -> sqlite3.Connection:
    con = sqlite3.connect(str(db), timeout=30, isolation_level=None)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute("PRAGMA busy_timeout=30000")
    return con


def public(row, *, brief: bool = False) -> dict:
    out = {
        "id": row["id"],
        "kind": row["kind"],
        "status": row["status"],
        "progress": row["progress"],
        "stage": row["stage"],
        "error": row["error"],
        "verdict": row["verdict"],
        "created": row["created"],
        "updated": row["updated"],
    }
    if not brief:
        out["result"] = json.loads(row["result"]) if row["result"] else None
    return out


def update(db: str, job_id: str, **fields) -> None:
    fields["updated"] = time.time()
    cols = ", ".join(f"{k}=?" for k in fields)
    with connect(Path(db)) as con:
        con.execute(f"UPDATE jobs SET {cols} WHERE id=?", (*fields.values(), job_id))
