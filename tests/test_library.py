"""The team library store (wispsim/library.py): saving, ownership, the trash, export/import, several
writer processes at once, and the `wispsim library` command."""

from __future__ import annotations

import datetime as dt
import json
import multiprocessing as mp
import sqlite3
import subprocess
import sys

import pytest

import wispsim
from wispsim.library import LibraryError, LibraryStore, default_path


@pytest.fixture
def scn():
    return wispsim.preset("fig1")


@pytest.fixture
def store(tmp_path):
    return LibraryStore(str(tmp_path / "lib.sqlite3"))


SUMMARY = {"peak_root_moment_Nm": 1.5, "root_moment_ratio": 0.25, "peak_tip_deflection_m": 0.01}


def test_env_path_and_relative_base(tmp_path, monkeypatch):
    monkeypatch.setenv("WISPSIM_LIBRARY", str(tmp_path / "lib.sqlite3"))
    assert LibraryStore().path == str(tmp_path / "lib.sqlite3")
    monkeypatch.delenv("WISPSIM_LIBRARY")
    assert LibraryStore().path == "./wispsim-library.sqlite3"
    assert default_path(base=tmp_path) == str(tmp_path / "wispsim-library.sqlite3")
    monkeypatch.setenv("WISPSIM_LIBRARY", "data/lib.sqlite3")
    assert default_path(base=tmp_path) == str(tmp_path / "data" / "lib.sqlite3")
    monkeypatch.setenv("WISPSIM_LIBRARY", "/abs/lib.sqlite3")
    assert default_path(base=tmp_path) == "/abs/lib.sqlite3"


def test_save_records_owner_and_time_and_loads_back(store, scn):
    before = dt.datetime.now(dt.timezone.utc).replace(microsecond=0)
    i = store.save("fig1 baseline", "the paper's case", scn, SUMMARY, owner="ada")
    j = store.save("anon", "", scn)
    rows = store.list()
    assert [r["id"] for r in rows] == [j, i]
    assert rows[1]["owner"] == "ada" and rows[0]["owner"] == "anonymous"
    saved = dt.datetime.fromisoformat(rows[1]["created_utc"])
    assert before <= saved <= dt.datetime.now(dt.timezone.utc) and saved.utcoffset() == dt.timedelta(0)
    assert rows[1]["peak_root_moment_Nm"] == 1.5 and rows[1]["note"] == "the paper's case"
    meta, loaded = store.load(i)
    assert loaded == scn and meta["name"] == "fig1 baseline" and meta["owner"] == "ada"
    with sqlite3.connect(store.path) as con:
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    with pytest.raises(LibraryError, match="name"):
        store.save("  ", "", scn)
    with pytest.raises(LibraryError, match="at most 200"):
        store.save("x" * 201, "", scn)
    with pytest.raises(LibraryError, match="no library entry"):
        store.load(12345)


def test_only_the_owner_renames_deletes_and_restores(store, scn):
    i = store.save("mine", "", scn, owner="ada")
    r0 = store.revision()
    for verb, call in (("rename", lambda u: store.rename(i, "taken", u)), ("delete", lambda u: store.delete(i, u))):
        with pytest.raises(LibraryError, match=f"belongs to ada; only its owner can {verb}"):
            call("bob")
        with pytest.raises(LibraryError, match="only its owner"):
            call("anonymous")
    assert store.revision() == r0, "a refused change must not count as one"
    assert store.list()[0]["name"] == "mine"

    store.rename(i, "  renamed  ", "ada")
    row = store.list()[0]
    assert row["name"] == "renamed" and row["updated_utc"] is not None
    store.delete(i, "ada")
    assert store.list() == [] and [r["id"] for r in store.list(trash=True)] == [i]
    with pytest.raises(LibraryError, match="no library entry"):
        store.load(i)  # a deleted entry is not loadable until restored
    with pytest.raises(LibraryError, match="only its owner can restore"):
        store.restore(i, "bob")
    with pytest.raises(LibraryError, match="not|no library entry"):
        store.rename(i, "x", "ada")  # not in the library any more
    store.restore(i, "ada")
    assert store.list()[0]["name"] == "renamed" and store.list(trash=True) == []
    assert store.load(i)[1] == scn
    assert store.revision() == r0 + 3


def test_trash_is_purged_after_its_time(store, scn, monkeypatch):
    old = store.save("old", "", scn, owner="ada")
    store.delete(old, "ada")
    long_ago = (dt.datetime.now(dt.timezone.utc) - dt.timedelta(days=31)).isoformat(timespec="seconds")
    with sqlite3.connect(store.path) as con:
        con.execute("UPDATE entries SET deleted_utc = ? WHERE id = ?", (long_ago, old))
    recent = store.save("recent", "", scn, owner="bob")
    store.delete(recent, "bob")  # any delete purges what has been in the trash longer than TRASH_DAYS
    assert [r["id"] for r in store.list(trash=True)] == [recent]


def test_opens_a_library_saved_before_owners_existed(tmp_path, scn):
    path = tmp_path / "old.sqlite3"
    with sqlite3.connect(path) as con:  # the first release's schema, with one entry
        con.executescript("CREATE TABLE entries (id INTEGER PRIMARY KEY AUTOINCREMENT, name TEXT NOT NULL, "
                          "note TEXT NOT NULL DEFAULT '', created_utc TEXT NOT NULL, scenario_json TEXT NOT NULL, "
                          "peak_root_moment_Nm REAL, root_moment_ratio REAL, peak_tip_deflection_m REAL);")
        con.execute("INSERT INTO entries (name, created_utc, scenario_json) VALUES (?, ?, ?)",
                    ("legacy", "2026-01-02T03:04:05+00:00", scn.to_json(indent=None)))
    store = LibraryStore(str(path))
    (row,) = store.list()
    assert row["name"] == "legacy" and row["owner"] == "anonymous" and row["deleted_utc"] is None
    store.delete(row["id"], "anonymous")
    assert store.list(trash=True)[0]["name"] == "legacy"


def test_rejects_tampered_entry(store, scn):
    i = store.save("x", "", scn)
    with sqlite3.connect(store.path) as con:
        con.execute("UPDATE entries SET scenario_json = ? WHERE id = ?", (json.dumps({"spin": 1}), i))
    with pytest.raises(LibraryError, match="no longer validates"):
        store.load(i)


def test_unwritable_path_is_a_clear_error(scn):
    with pytest.raises(LibraryError, match="cannot open|database"):
        LibraryStore("/nonexistent-dir/x/lib.sqlite3").save("a", "", scn)


def test_export_import_round_trip_is_idempotent_and_all_or_nothing(tmp_path, store, scn):
    a = store.save("a", "note a", scn, SUMMARY, owner="ada")
    b = store.save("b", "", scn.with_overrides({"spin.omega_rad_s": [0.02, 0, 0]}), owner="bob")
    store.delete(b, "bob")
    dump = json.loads(json.dumps(store.export()))  # through JSON text, as the file is
    assert dump["format"] == "wispsim-library" and len(dump["entries"]) == 2

    other = LibraryStore(str(tmp_path / "other.sqlite3"))
    assert other.import_(dump) == (2, 0)
    assert other.import_(dump) == (0, 2)
    (row,) = other.list()
    assert (row["name"], row["owner"], row["note"], row["peak_root_moment_Nm"]) == ("a", "ada", "note a", 1.5)
    assert row["created_utc"] == store.list()[0]["created_utc"]
    assert other.load(row["id"])[1] == store.load(a)[1]
    (gone,) = other.list(trash=True)
    assert gone["owner"] == "bob" and gone["deleted_utc"] is not None
    other.restore(gone["id"], "bob")
    assert other.load(gone["id"])[1].spin["omega_rad_s"] == [0.02, 0, 0]

    bad = json.loads(json.dumps(dump))
    bad["entries"].append({"name": "broken", "created_utc": "2026-01-01T00:00:00+00:00",
                           "scenario": {"spin": {"omega_rad_s": "fast"}}})
    fresh = LibraryStore(str(tmp_path / "fresh.sqlite3"))
    with pytest.raises(LibraryError, match=r"entry 2 \('broken'\): scenario"):
        fresh.import_(bad)
    assert fresh.list() == [] and fresh.list(trash=True) == [], "a refused import must write nothing"
    with pytest.raises(LibraryError, match="not a library export"):
        fresh.import_({"entries": []})


def _writer(path: str, k: int, n: int, scn_json: str, barrier) -> None:
    store = LibraryStore(path)
    scn = wispsim.Scenario.from_json(scn_json)
    user = f"user{k}"
    barrier.wait()
    ids = [store.save(f"{user}-{j}", "", scn, {"peak_root_moment_Nm": float(j)}, owner=user) for j in range(n)]
    for i in ids[::2]:
        store.delete(i, user)
    for i in ids[1::4]:
        store.rename(i, f"{user}-renamed-{i}", user)


def test_parallel_writer_processes_lose_nothing(tmp_path, scn):
    path, writers, n = str(tmp_path / "lib.sqlite3"), 4, 12
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(writers)
    procs = [ctx.Process(target=_writer, args=(path, k, n, scn.to_json(indent=None), barrier)) for k in range(writers)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    assert [p.exitcode for p in procs] == [0] * writers
    store = LibraryStore(path)
    live, trash = store.list(), store.list(trash=True)
    assert len(live) + len(trash) == writers * n
    for k in range(writers):
        mine = [r for r in live if r["owner"] == f"user{k}"]
        assert len(mine) == n // 2 and len([r for r in trash if r["owner"] == f"user{k}"]) == n // 2
        assert sum("renamed" in r["name"] for r in mine) == len(range(1, n, 4))
    # every save, delete and rename counted once: n saves + n/2 deletes + n/4 renames per writer
    assert store.revision() == writers * (n + n // 2 + len(range(1, n, 4)))


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "wispsim", *args], capture_output=True, text=True, timeout=120, **kw)


def test_cli_export_and_import(tmp_path, store, scn):
    store.save("a", "", scn, owner="ada")
    out = tmp_path / "backup.json"
    r = _cli("library", "export", "--library", store.path, "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["entries"][0]["owner"] == "ada"
    r = _cli("library", "export", "--library", store.path)  # to standard output
    assert json.loads(r.stdout)["entries"][0]["name"] == "a"

    target = tmp_path / "restored.sqlite3"
    r = _cli("library", "import", str(out), "--library", str(target))
    assert r.returncode == 0 and "1 added, 0 already there" in r.stdout, r.stdout + r.stderr
    assert LibraryStore(str(target)).list()[0]["owner"] == "ada"

    out.write_text("{not json")
    r = _cli("library", "import", str(out), "--library", str(target))
    assert r.returncode == 2 and "error" in r.stderr and "JSON" in r.stderr
