"""The team library: saved scenarios in an embedded SQLite database (stdlib ``sqlite3``).

- Path from ``WISPSIM_LIBRARY`` (default ``./wispsim-library.sqlite3``); in Docker, a volume.
- WAL journal + ``synchronous=FULL``: a committed save survives a crash of the server or the
  machine; readers never block the writer.
- Every save is one ``BEGIN IMMEDIATE`` ... ``COMMIT`` transaction on its own connection, with a
  busy timeout, so concurrent saves from several sessions / processes serialise and none is lost.
- Stored scenarios are re-validated with ``Scenario.from_json`` when loaded (parsed as data only).

No panel import: the UI is ``app/library.py``.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import sqlite3

from wispsim import Scenario

ENV_VAR = "WISPSIM_LIBRARY"
DEFAULT_PATH = "./wispsim-library.sqlite3"
MAX_NAME = 200
MAX_NOTE = 4000
MAX_LIST = 1000

SCHEMA = """
CREATE TABLE IF NOT EXISTS entries (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    name TEXT NOT NULL,
    note TEXT NOT NULL DEFAULT '',
    created_utc TEXT NOT NULL,
    scenario_json TEXT NOT NULL,
    peak_root_moment_Nm REAL,
    root_moment_ratio REAL,
    peak_tip_deflection_m REAL
);
CREATE INDEX IF NOT EXISTS entries_created ON entries (created_utc);
"""


class LibraryError(ValueError):
    """A save or load that was refused (bad name, unreadable entry, database unavailable)."""


def default_path(base: str | os.PathLike | None = None) -> str:
    """``WISPSIM_LIBRARY`` or ``./wispsim-library.sqlite3``; a relative path is taken relative to
    ``base`` (the app passes the directory `panel serve app` runs from: Bokeh changes the working
    directory to app/ while it builds a session, so "./" alone would be ambiguous)."""
    path = os.environ.get(ENV_VAR) or DEFAULT_PATH
    if base is not None and not os.path.isabs(path):
        path = os.path.join(os.fspath(base), path)
    return os.path.normpath(path) if base is not None else path


class LibraryStore:
    def __init__(self, path: str | None = None):
        self.path = path or default_path()
        self._initialised = False

    @contextlib.contextmanager
    def _connect(self):
        try:
            con = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        except sqlite3.Error as exc:
            raise LibraryError(f"cannot open the library database {self.path!r}: {exc}") from None
        try:
            con.execute("PRAGMA journal_mode=WAL")
            con.execute("PRAGMA synchronous=FULL")
            con.execute("PRAGMA busy_timeout=30000")
            if not self._initialised:
                con.executescript(SCHEMA)
                self._initialised = True
            yield con
        except sqlite3.Error as exc:
            raise LibraryError(f"library database error ({self.path}): {exc}") from None
        finally:
            con.close()

    def save(self, name: str, note: str, scenario: Scenario, summary: dict | None = None) -> int:
        """Save one entry in one transaction; returns its id."""
        name = (name or "").strip()
        note = (note or "").strip()
        if not name:
            raise LibraryError("give the entry a name")
        if len(name) > MAX_NAME:
            raise LibraryError(f"name is {len(name)} characters (at most {MAX_NAME})")
        if len(note) > MAX_NOTE:
            raise LibraryError(f"note is {len(note)} characters (at most {MAX_NOTE})")
        if not isinstance(scenario, Scenario):
            raise LibraryError("nothing to save: no valid scenario")
        s = summary or {}
        row = (name, note, dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
               scenario.to_json(indent=None), s.get("peak_root_moment_Nm"), s.get("root_moment_ratio"),
               s.get("peak_tip_deflection_m"))
        with self._connect() as con:
            con.execute("BEGIN IMMEDIATE")
            try:
                cur = con.execute("INSERT INTO entries (name, note, created_utc, scenario_json, peak_root_moment_Nm, "
                                  "root_moment_ratio, peak_tip_deflection_m) VALUES (?, ?, ?, ?, ?, ?, ?)", row)
                con.execute("COMMIT")
            except BaseException:
                con.execute("ROLLBACK")
                raise
            return int(cur.lastrowid)

    def list(self, limit: int = MAX_LIST) -> list[dict]:
        """Newest first: id, name, note, created_utc, peak M, M/allowable, peak tip deflection."""
        with self._connect() as con:
            con.row_factory = sqlite3.Row
            rows = con.execute("SELECT id, name, note, created_utc, peak_root_moment_Nm, root_moment_ratio, "
                               "peak_tip_deflection_m FROM entries ORDER BY id DESC LIMIT ?",
                               (int(limit),)).fetchall()
        return [dict(r) for r in rows]

    def revision(self) -> tuple[int, int]:
        """(count, max id): cheap change detector for refreshing the list."""
        with self._connect() as con:
            n, m = con.execute("SELECT count(*), coalesce(max(id), 0) FROM entries").fetchone()
        return int(n), int(m)

    def load(self, entry_id: int) -> tuple[dict, Scenario]:
        with self._connect() as con:
            con.row_factory = sqlite3.Row
            row = con.execute("SELECT * FROM entries WHERE id = ?", (int(entry_id),)).fetchone()
        if row is None:
            raise LibraryError(f"no library entry with id {entry_id}")
        from wispsim import ScenarioError
        try:
            scn = Scenario.from_json(row["scenario_json"])
        except ScenarioError as exc:
            raise LibraryError(f"entry {row['name']!r} no longer validates: {exc}") from None
        meta = {k: row[k] for k in row.keys() if k != "scenario_json"}
        return meta, scn
