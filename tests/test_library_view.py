"""The library tab (app/library.py) without a browser: the buttons follow ownership, and rename,
delete and restore go through the store as the session's user."""

from __future__ import annotations

import asyncio
import pathlib
import sys
import types

import pytest

import wispsim
from wispsim.library import LibraryStore

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "app"))
pytest.importorskip("panel")
from library import LibraryView  # noqa: E402


@pytest.fixture
def store(tmp_path):
    s = LibraryStore(str(tmp_path / "lib.sqlite3"))
    scn = wispsim.preset("fig1")
    s.save("ada's", "", scn, owner="ada")
    s.save("bob's", "", scn, owner="bob")
    return s


def _view(store, user):
    state = types.SimpleNamespace(scenario=wispsim.preset("fig1"), result=None)
    return LibraryView(state, store, user=user)


def _select(view, name):
    view.table.selection = [list(view.table.value["name"]).index(name)]


def test_buttons_only_on_own_entries_and_changes_as_the_user(store):
    view = _view(store, "ada")
    assert list(view.table.value["owner"]) == ["bob", "ada"]
    _select(view, "bob's")
    assert not view.load_btn.disabled and view.rename_btn.disabled and view.delete_btn.disabled
    asyncio.run(view._delete())  # even if the button were pressed, the store refuses
    assert "only its owner can delete" in view.status.object and len(store.list()) == 2

    _select(view, "ada's")
    assert not view.rename_btn.disabled and not view.delete_btn.disabled
    view.new_name.value = "renamed by ada"
    asyncio.run(view._rename())
    assert "renamed by ada" in list(view.table.value["name"])
    _select(view, "renamed by ada")
    asyncio.run(view._delete())
    assert list(view.table.value["name"]) == ["bob's"]

    view.trash_toggle.value = True
    assert list(view.table.value["name"]) == ["renamed by ada"] and view.restore_btn.visible
    _select(view, "renamed by ada")
    assert not view.restore_btn.disabled and view.load_btn.disabled and view.save_btn.disabled
    asyncio.run(view._restore())
    assert view.table.value.empty
    view.trash_toggle.value = False
    assert sorted(view.table.value["name"]) == ["bob's", "renamed by ada"]


def test_anonymous_without_sign_in(store):
    view = _view(store, None)
    assert view.user == "anonymous"
    _select(view, "ada's")
    assert view.delete_btn.disabled


def test_save_says_the_entry_or_why_not_and_keeps_the_note_on_refusal(store):
    view = _view(store, "ada")
    view.state.result = types.SimpleNamespace(summary={})
    view.name.value, view.note.value = "", "why this run"
    asyncio.run(view._save())
    assert "Not saved: give the entry a name" in view.status.object
    assert view.note.value == "why this run" and len(store.list()) == 2  # nothing lost, nothing added

    view.name.value = "  second run "
    asyncio.run(view._save())
    (entry,) = [e for e in store.list() if e["name"] == "second run"]
    assert f"Saved “second run” (entry {entry['id']})." in view.status.object
    assert view.note.value == "" and entry["owner"] == "ada" and "second run" in list(view.table.value["name"])
