"""The team library: saved scenarios with their owner, in an embedded SQLite database (stdlib ``sqlite3``).

- Path from ``WISPSIM_LIBRARY`` (default ``./wispsim-library.sqlite3``); in Docker, a volume.
- WAL journal + ``synchronous=FULL``: a committed change survives a crash of the server or the
  machine; readers never block the writer.
- Every change (save, rename, delete, restore, import) is one ``BEGIN IMMEDIATE`` ... ``COMMIT``
  transaction on its own connection, with a busy timeout, so concurrent writers from several
  sessions / processes serialise and none is lost.
- Each entry records its owner (the signed-in user, or ``anonymous`` without sign-in) and when it
  was saved. Only the owner may rename, delete or restore it. Deleting moves it to the trash (a
  ``deleted_utc`` mark); it can be restored for ``TRASH_DAYS`` days, then it is purged.
- Stored scenarios are re-validated with ``Scenario.from_json`` when loaded or imported.
- ``export``/``import_`` dump and load the whole library (trash included) as JSON: the backup.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import sqlite3
import time

from .scenario import Scenario, ScenarioError

ENV_VAR = "WISPSIM_LIBRARY"
DEFAULT_PATH = "./wispsim-library.sqlite3"
ANONYMOUS = "anonymous"
MAX_NAME = 200
MAX_NOTE = 4000
MAX_OWNER = 200
MAX_LIST = 1000
TRASH_DAYS = 30
EXPORT_FORMAT = "wispsim-library"
EXPORT_VERSION = 1
SUMMARY_FIELDS = ("peak_root_moment_Nm", "root_moment_ratio", "peak_tip_deflection_m")
LIST_FIELDS = ("id", "name", "note", "owner", "created_utc", "updated_utc", "deleted_utc", *SUMMARY_FIELDS)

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
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL);
INSERT OR IGNORE INTO meta (key, value) VALUES ('revision', 0);
"""
# columns added after the first release; a library saved before them is upgraded in place
ADDED_COLUMNS = {
    "owner": f"TEXT NOT NULL DEFAULT '{ANONYMOUS}'",
    "updated_utc": "TEXT",
    "deleted_utc": "TEXT",
}


class LibraryError(ValueError):
    """A library operation that was refused (bad name, not the owner, unreadable entry, no database)."""


def default_path(base: str | os.PathLike | None = None) -> str:
    """``WISPSIM_LIBRARY`` or ``./wispsim-library.sqlite3``; a relative path is taken relative to
    ``base`` (the app passes the directory `panel serve app` runs from: Bokeh changes the working
    directory to app/ while it builds a session, so "./" alone would be ambiguous)."""
    path = os.environ.get(ENV_VAR) or DEFAULT_PATH
    if base is not None and not os.path.isabs(path):
        path = os.path.join(os.fspath(base), path)
    return os.path.normpath(path) if base is not None else path


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def _clean_name(name) -> str:
    if name is not None and not isinstance(name, str):
        raise LibraryError("name must be text")
    name = (name or "").strip()
    if not name:
        raise LibraryError("give the entry a name")
    if len(name) > MAX_NAME:
        raise LibraryError(f"name is {len(name)} characters (at most {MAX_NAME})")
    return name


def _clean_note(note) -> str:
    if note is not None and not isinstance(note, str):
        raise LibraryError("note must be text")
    note = (note or "").strip()
    if len(note) > MAX_NOTE:
        raise LibraryError(f"note is {len(note)} characters (at most {MAX_NOTE})")
    return note


def _clean_owner(owner) -> str:
    if not isinstance(owner, str) or not owner.strip() or len(owner.strip()) > MAX_OWNER:
        raise LibraryError(f"owner must be a user name of 1 to {MAX_OWNER} characters, got {owner!r:.80}")
    return owner.strip()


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
            _use_wal(con)
            con.execute("PRAGMA synchronous=FULL")
            con.execute("PRAGMA busy_timeout=30000")
            if not self._initialised:
                self._initialise(con)
            con.row_factory = sqlite3.Row
            yield con
        except sqlite3.Error as exc:
            raise LibraryError(f"library database error ({self.path}): {exc}") from None
        finally:
            con.close()

    def _initialise(self, con):
        con.execute("BEGIN IMMEDIATE")  # two processes opening a new library must not both add columns
        try:
            for stmt in filter(str.strip, SCHEMA.split(";")):
                con.execute(stmt)
            have = {row[1] for row in con.execute("PRAGMA table_info(entries)")}
            for column, decl in ADDED_COLUMNS.items():
                if column not in have:
                    con.execute(f"ALTER TABLE entries ADD COLUMN {column} {decl}")
            con.execute("CREATE INDEX IF NOT EXISTS entries_deleted ON entries (deleted_utc)")
            con.execute("COMMIT")
        except BaseException:
            con.execute("ROLLBACK")
            raise
        self._initialised = True

    @contextlib.contextmanager
    def _write(self):
        """One write transaction that also bumps the revision the sessions poll."""
        with self._connect() as con:
            con.execute("BEGIN IMMEDIATE")
            try:
                yield con
                con.execute("UPDATE meta SET value = value + 1 WHERE key = 'revision'")
                con.execute("COMMIT")
            except BaseException:
                con.execute("ROLLBACK")
                raise

    # ---- writing ------------------------------------------------------------------------------
    def save(self, name: str, note: str, scenario: Scenario, summary: dict | None = None,
             owner: str = ANONYMOUS) -> int:
        """Save one entry owned by ``owner``; returns its id."""
        name, note, owner = _clean_name(name), _clean_note(note), _clean_owner(owner)
        if not isinstance(scenario, Scenario):
            raise LibraryError("nothing to save: no valid scenario")
        s = summary or {}
        with self._write() as con:
            cur = con.execute(
                "INSERT INTO entries (name, note, owner, created_utc, scenario_json, peak_root_moment_Nm, "
                "root_moment_ratio, peak_tip_deflection_m) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (name, note, owner, _now(), scenario.to_json(indent=None), *(s.get(k) for k in SUMMARY_FIELDS)))
            return int(cur.lastrowid)

    def _owned(self, con, entry_id: int, user: str, verb: str, in_trash: bool) -> sqlite3.Row:
        row = con.execute("SELECT id, name, owner, deleted_utc FROM entries WHERE id = ?", (int(entry_id),)).fetchone()
        if row is None or (row["deleted_utc"] is not None) != in_trash:
            where = "in the trash" if in_trash else "in the library"
            raise LibraryError(f"no library entry with id {entry_id} {where}")
        if row["owner"] != user:
            raise LibraryError(f"“{row['name']}” belongs to {row['owner']}; only its owner can {verb} it")
        return row

    def rename(self, entry_id: int, name: str, user: str) -> None:
        name = _clean_name(name)
        with self._write() as con:
            self._owned(con, entry_id, user, "rename", in_trash=False)
            con.execute("UPDATE entries SET name = ?, updated_utc = ? WHERE id = ?", (name, _now(), int(entry_id)))

    def delete(self, entry_id: int, user: str) -> None:
        """Move the entry to the trash (restorable for TRASH_DAYS days); purge what expired there."""
        with self._write() as con:
            self._owned(con, entry_id, user, "delete", in_trash=False)
            con.execute("UPDATE entries SET deleted_utc = ? WHERE id = ?", (_now(), int(entry_id)))
            cutoff = (dt.datetime.now(dt.timezone.utc) - dt.timedelta(days=TRASH_DAYS)).isoformat(timespec="seconds")
            con.execute("DELETE FROM entries WHERE deleted_utc IS NOT NULL AND deleted_utc < ?", (cutoff,))

    def restore(self, entry_id: int, user: str) -> None:
        with self._write() as con:
            self._owned(con, entry_id, user, "restore", in_trash=True)
            con.execute("UPDATE entries SET deleted_utc = NULL, updated_utc = ? WHERE id = ?", (_now(), int(entry_id)))

    # ---- reading ------------------------------------------------------------------------------
    def list(self, limit: int = MAX_LIST, trash: bool = False) -> list[dict]:
        """Newest first, without the scenario: the library, or (``trash=True``) the deleted entries."""
        where = "deleted_utc IS NOT NULL" if trash else "deleted_utc IS NULL"
        with self._connect() as con:
            rows = con.execute(f"SELECT {', '.join(LIST_FIELDS)} FROM entries WHERE {where} "
                               "ORDER BY id DESC LIMIT ?", (int(limit),)).fetchall()
        return [dict(r) for r in rows]

    def revision(self) -> int:
        """Counts every committed change: cheap change detector for refreshing the list."""
        with self._connect() as con:
            return int(con.execute("SELECT value FROM meta WHERE key = 'revision'").fetchone()[0])

    def load(self, entry_id: int) -> tuple[dict, Scenario]:
        with self._connect() as con:
            row = con.execute("SELECT * FROM entries WHERE id = ? AND deleted_utc IS NULL", (int(entry_id),)).fetchone()
        if row is None:
            raise LibraryError(f"no library entry with id {entry_id}")
        try:
            scn = Scenario.from_json(row["scenario_json"])
        except ScenarioError as exc:
            raise LibraryError(f"entry {row['name']!r} no longer validates: {exc}") from None
        meta = {k: row[k] for k in row.keys() if k != "scenario_json"}
        return meta, scn

    # ---- backup -------------------------------------------------------------------------------
    def export(self) -> dict:
        """The whole library, trash included, oldest first, scenarios as JSON objects."""
        with self._connect() as con:
            rows = con.execute("SELECT * FROM entries ORDER BY id").fetchall()
        entries = []
        for r in rows:
            e = {k: r[k] for k in LIST_FIELDS if k != "id"}
            e["scenario"] = json.loads(r["scenario_json"])
            entries.append(e)
        return {"format": EXPORT_FORMAT, "version": EXPORT_VERSION, "exported_utc": _now(), "entries": entries}

    def import_(self, data: dict) -> tuple[int, int]:
        """Add the entries of an ``export`` (new ids; owners and times kept). All or nothing: one bad
        entry refuses the whole file, naming it. An entry already present (same owner, name, time and
        scenario) is skipped, so importing the same backup twice adds nothing. Returns (added, skipped)."""
        if not isinstance(data, dict) or data.get("format") != EXPORT_FORMAT:
            raise LibraryError(f"not a library export: expected an object with \"format\": \"{EXPORT_FORMAT}\"")
        if data.get("version") != EXPORT_VERSION:
            raise LibraryError(f"export version {data.get('version')!r}: this wispsim reads version {EXPORT_VERSION}")
        if not isinstance(data.get("entries"), list):
            raise LibraryError("\"entries\" must be a list")
        rows = [self._import_row(i, e) for i, e in enumerate(data["entries"])]
        added = 0
        with self._write() as con:
            for row in rows:
                if con.execute("SELECT 1 FROM entries WHERE owner = ? AND name = ? AND created_utc = ? AND "
                               "scenario_json = ?", (row[2], row[0], row[3], row[6])).fetchone():
                    continue
                con.execute("INSERT INTO entries (name, note, owner, created_utc, updated_utc, deleted_utc, "
                            "scenario_json, peak_root_moment_Nm, root_moment_ratio, peak_tip_deflection_m) "
                            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", row)
                added += 1
        return added, len(rows) - added

    @staticmethod
    def _import_row(i: int, e) -> tuple:
        try:
            if not isinstance(e, dict):
                raise LibraryError("must be an object")
            times = []
            for key in ("created_utc", "updated_utc", "deleted_utc"):
                value = e.get(key)
                if value is None and key != "created_utc":
                    times.append(None)
                    continue
                try:
                    times.append(dt.datetime.fromisoformat(value).isoformat(timespec="seconds"))
                except (TypeError, ValueError):
                    raise LibraryError(f"{key} {value!r:.40}: expected an ISO 8601 time") from None
            summary = []
            for key in SUMMARY_FIELDS:
                value = e.get(key)
                if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                    raise LibraryError(f"{key} {value!r:.40}: expected a number or null")
                summary.append(None if value is None else float(value))
            try:
                scenario = Scenario.from_json(json.dumps(e.get("scenario")))
            except ScenarioError as exc:
                raise LibraryError(f"scenario: {exc}") from None
            return (_clean_name(e.get("name")), _clean_note(e.get("note")), _clean_owner(e.get("owner", ANONYMOUS)),
                    times[0], times[1], times[2], scenario.to_json(indent=None), *summary)
        except LibraryError as exc:
            name = e.get("name") if isinstance(e, dict) else None
            raise LibraryError(f"entry {i}" + (f" ({name!r:.60})" if name else "") + f": {exc}") from None


def _use_wal(con, wait_s: float = 30.0) -> None:
    """Switch the file to WAL once (it stays so). SQLite answers a journal-mode change that meets
    another connection with "database is locked" at once, without its busy timeout: several
    processes opening a new library together retry here."""
    deadline = time.monotonic() + wait_s
    while con.execute("PRAGMA journal_mode").fetchone()[0].lower() != "wal":
        try:
            con.execute("PRAGMA journal_mode=WAL")
        except sqlite3.OperationalError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
