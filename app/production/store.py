"""The results of every inspection of a plan, kept in SQLite (``results.sqlite`` under ``--db DIR``):
one row per inspected part (plan name and version, part name or serial, scan, time, status,
verdict) and one per characteristic (value, limits, verdict). History survives restarts and is
read back in part order (the order the parts were inspected in)."""

from __future__ import annotations

import datetime as _dt
import json
import sqlite3
from contextlib import closing
from pathlib import Path

from scanqc.app.production.characteristics import Characteristic
from scanqc.registration.errors import InputError

SCHEMA = """
CREATE TABLE IF NOT EXISTS parts (id INTEGER PRIMARY KEY AUTOINCREMENT, plan TEXT NOT NULL, plan_version INTEGER NOT
         NULL,
  part TEXT NOT NULL, scan TEXT NOT NULL, time TEXT NOT NULL, status TEXT NOT NULL, verdict TEXT, reason TEXT,
  summary TEXT);
CREATE TABLE IF NOT EXISTS chars (part_id INTEGER NOT NULL REFERENCES parts(id) ON DELETE CASCADE, name TEXT NOT NULL,
  value REAL NOT NULL, lsl REAL, usl REAL, verdict TEXT, resolution REAL NOT NULL DEFAULT 0, PRIMARY KEY (part_id,
         name));
CREATE INDEX IF NOT EXISTS parts_plan ON parts(plan, id);
"""


_HEADER = b"SQLite format 3\x00"


def _check_database(path: Path) -> None:
    """Refuse a results file that is not an SQLite database (garbage, a half-written copy) before anything
    opens it for writing: sqlite would otherwise fail on the first query, or a later write could go into it."""
    if not path.exists() or path.stat().st_size == 0:
        return
    with open(path, "rb") as fh:
        head = fh.read(len(_HEADER))
    if head != _HEADER:
        raise InputError(
            "not an SQLite database (its first bytes are not SQLite's header): the results kept "
            "there cannot be read; move it aside to start a new one",
            path=str(path),
        )


class ResultStore:
    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / "results.sqlite"
        _check_database(self.path)
        try:
            with closing(self._connect()) as db, db:
                db.executescript(SCHEMA)
                have = {r[1] for r in db.execute("PRAGMA table_info(chars)")}
                for col, kind in (("unit", "TEXT NOT NULL DEFAULT ''"), ("rank", "INTEGER NOT NULL DEFAULT 0")):
                    if col not in have:  # a store from before the column: it gains it, its rows keep theirs
                        db.execute(f"ALTER TABLE chars ADD COLUMN {col} {kind}")
        except sqlite3.DatabaseError as exc:  # a damaged file behind a valid header
            raise InputError(f"not a usable results database ({exc})", path=str(self.path)) from None

    def _connect(self) -> sqlite3.Connection:
        db = sqlite3.connect(self.path, timeout=30)
        db.execute("PRAGMA foreign_keys = ON")
        return db

    def add(
        self,
        *,
        plan,
        part: str,
        scan: str,
        status: str,
        verdict: str | None,
        reason: str,
        chars: list[Characteristic],
        summary: dict | None = None,
    ) -> int:
        """Store one inspected part (in one transaction); returns its row id."""
        now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        with closing(self._connect()) as db, db:
            cur = db.execute(
                "INSERT INTO parts (plan, plan_version, part, scan, time, status, verdict, reason, summary) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    plan.name,
                    plan.version,
                    part,
                    scan,
                    now,
                    status,
                    verdict,
                    reason,
                    None if summary is None else json.dumps(summary, allow_nan=False),
                ),
            )
            pid = int(cur.lastrowid)
            db.executemany(
                "INSERT INTO chars (part_id, name, value, lsl, usl, verdict, resolution, unit, rank) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [(pid, c.name, c.value, c.lsl, c.usl, c.verdict, c.resolution, c.unit, c.rank) for c in chars],
            )
        return pid

    def plans(self) -> list[str]:
        with closing(self._connect()) as db:
            return [r[0] for r in db.execute("SELECT DISTINCT plan FROM parts ORDER BY plan")]

    def parts(self, plan: str) -> list[dict]:
        with closing(self._connect()) as db:
            rows = db.execute(
                "SELECT id, plan_version, part, scan, time, status, verdict, reason FROM parts WHERE plan = ? "
                "ORDER BY id",
                (plan,),
            ).fetchall()
        keys = ("id", "plan_version", "part", "scan", "time", "status", "verdict", "reason")
        return [dict(zip(keys, r)) for r in rows]

    def series(self, plan: str) -> tuple[list[dict], dict[str, dict]]:
        """(the plan's parts in order, {characteristic: {"values": one per part (NaN where not measured),
        "lsl", "usl", "resolution"}}); a characteristic's limits are its latest part's (a new plan version may change
        them)."""
        parts = self.parts(plan)
        at = {p["id"]: k for k, p in enumerate(parts)}
        with closing(self._connect()) as db:
            rows = db.execute(
                "SELECT c.part_id, c.name, c.value, c.lsl, c.usl, c.resolution, c.unit, c.rank FROM chars c "
                "JOIN parts p ON p.id = c.part_id WHERE p.plan = ? ORDER BY c.part_id",
                (plan,),
            ).fetchall()
        out: dict[str, dict] = {}
        for pid, name, value, lsl, usl, res, unit, rank in rows:
            s = out.setdefault(name, {"values": [float("nan")] * len(parts)})
            s["values"][at[pid]] = float(value)
            s.update(lsl=lsl, usl=usl, resolution=res, unit=unit, rank=rank)
        return parts, out
