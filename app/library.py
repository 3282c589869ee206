"""Team library UI: save the current scenario with a name and note; list, load, rename, delete and
restore entries.

The store is ``wispsim.library.LibraryStore`` (SQLite, shared by every session of the server). Each
entry belongs to the user who saved it (the signed-in user, or "anonymous"); the store refuses a
rename, delete or restore by anyone else, and the buttons are only enabled on one's own entries.
Deleted entries go to the trash ("Show trash"), where their owner can restore them. The list
refreshes after a change and every few seconds when another session has changed something.
"""

from __future__ import annotations

import asyncio
import html

import pandas as pd
import panel as pn
from panel.io.state import set_curdoc

from wispsim.library import ANONYMOUS, TRASH_DAYS, LibraryError, LibraryStore

COLUMNS = ["id", "name", "note", "owner", "saved (UTC)", "peak M (N·m)", "% allowable", "peak tip (m)"]
REFRESH_MS = 5000


def _utc(text: str | None) -> str:
    return (text or "").replace("T", " ").replace("+00:00", "")


def _frame(rows: list[dict], trash: bool = False) -> pd.DataFrame:
    data = [{"id": r["id"], "name": r["name"], "note": r["note"], "owner": r["owner"],
             "saved (UTC)": _utc(r["deleted_utc"] if trash else r["created_utc"]),
             "peak M (N·m)": r["peak_root_moment_Nm"],
             "% allowable": None if r["root_moment_ratio"] is None else 100 * r["root_moment_ratio"],
             "peak tip (m)": r["peak_tip_deflection_m"]} for r in rows]
    return pd.DataFrame(data, columns=COLUMNS)


class LibraryView:
    def __init__(self, state, store: LibraryStore | None = None, user: str | None = None):
        self.state = state
        self.store = store or LibraryStore()
        self.user = user or ANONYMOUS
        self.name = pn.widgets.TextInput(label="Name", placeholder="e.g. fig1 at 2 deg/s", max_length=200,
                                         css_classes=["ws-lib-name"],
                                         sizing_mode="stretch_width")
        self.note = pn.widgets.TextAreaInput(label="Note", placeholder="what this run is for", max_length=4000,
                                             css_classes=["ws-lib-note"],
                                             height=70, sizing_mode="stretch_width")
        self.save_btn = pn.widgets.Button(label="Save current scenario", button_type="primary",
                                          css_classes=["ws-lib-save"])
        self.load_btn = pn.widgets.Button(label="Load selected", button_type="success", disabled=True,
                                          css_classes=["ws-lib-load"])
        self.refresh_btn = pn.widgets.Button(label="Refresh", button_type="default")
        self.new_name = pn.widgets.TextInput(placeholder="new name", max_length=200, width=200,
                                             css_classes=["ws-lib-new-name"])
        self.rename_btn = pn.widgets.Button(label="Rename", disabled=True, css_classes=["ws-lib-rename"])
        self.delete_btn = pn.widgets.Button(label="Delete", button_type="danger", disabled=True,
                                            css_classes=["ws-lib-delete"])
        self.restore_btn = pn.widgets.Button(label="Restore", button_type="warning", disabled=True, visible=False,
                                             css_classes=["ws-lib-restore"])
        self.trash_toggle = pn.widgets.Toggle(name="Show trash", value=False, css_classes=["ws-lib-trash"])
        self.status = pn.pane.Alert("", alert_type="light", visible=False, sizing_mode="stretch_width",
                                    css_classes=["ws-lib-status"])
        self.table = pn.widgets.Tabulator(
            _frame([]), show_index=False, selectable=1, disabled=True, height=330, sizing_mode="stretch_width",
            layout="fit_data_stretch", pagination=None, hidden_columns=["id"], css_classes=["ws-lib-table"],
            formatters={"name": {"type": "plaintext"}, "note": {"type": "plaintext"},  # escapes user text
                        "owner": {"type": "plaintext"},
                        "peak M (N·m)": {"type": "money", "precision": 3, "symbol": ""},
                        "% allowable": {"type": "money", "precision": 1, "symbol": ""},
                        "peak tip (m)": {"type": "money", "precision": 4, "symbol": ""}},
        )
        self.save_btn.on_click(self._save)
        self.load_btn.on_click(self._load)
        self.refresh_btn.on_click(lambda *_: self.refresh())
        self.rename_btn.on_click(self._rename)
        self.delete_btn.on_click(self._delete)
        self.restore_btn.on_click(self._restore)
        self.trash_toggle.param.watch(lambda *_: self.refresh(), "value")
        self.table.param.watch(lambda *_: self._enable(), "selection")
        self._revision = None
        self.refresh()
        self.panel = pn.Column(
            pn.pane.Markdown("### Team library\nEveryone on this server shares these entries "
                             f"(SQLite: `{self.store.path}`). You are **{html.escape(self.user)}**: you can "
                             "rename and delete the entries you saved; deleted entries stay in the trash "
                             f"for {TRASH_DAYS} days, where you can restore them."),
            pn.Row(pn.Column(self.name, self.note, pn.Row(self.save_btn), width=330),
                   pn.Column(pn.Row(self.load_btn, self.refresh_btn, self.trash_toggle),
                             pn.Row(self.new_name, self.rename_btn, self.delete_btn, self.restore_btn),
                             self.table, sizing_mode="stretch_width"),
                   sizing_mode="stretch_width"),
            self.status, sizing_mode="stretch_width",
        )

    def start_polling(self):
        """Refresh when another session or server saved (cheap revision check every few seconds).

        An asyncio task, not a periodic callback: Panel marks the session busy for every periodic
        callback, which flashed the busy indicator in every open page every few seconds.
        """
        doc = pn.state.curdoc

        def refresh_in_session():
            with set_curdoc(doc):
                self.refresh()

        async def poll():
            while True:
                await asyncio.sleep(REFRESH_MS / 1000)
                try:
                    revision = await asyncio.to_thread(self.store.revision)
                except LibraryError:
                    continue
                if revision != self._revision:
                    doc.add_next_tick_callback(refresh_in_session)

        def start():
            task = asyncio.ensure_future(poll())
            doc.on_session_destroyed(lambda _ctx: task.cancel())

        doc.add_next_tick_callback(start)  # on the event loop: the tab is built in a worker thread (main.py)

    def _say(self, text, kind="success"):
        self.status.object, self.status.alert_type, self.status.visible = html.escape(text), kind, bool(text)

    def refresh(self):
        trash = self.trash_toggle.value
        try:
            rows = self.store.list(trash=trash)
            self._revision = self.store.revision()
        except LibraryError as exc:
            self._say(str(exc), "danger")
            return
        self.table.value = _frame(rows, trash)
        self.table.titles = {"saved (UTC)": "deleted (UTC)" if trash else "saved (UTC)"}
        self._enable()

    def _selected(self) -> tuple[int, str] | None:
        sel = self.table.selection
        if not sel or sel[0] >= len(self.table.value):
            return None
        row = self.table.value.iloc[sel[0]]
        return int(row["id"]), str(row["owner"])

    def _enable(self):
        trash, picked = self.trash_toggle.value, self._selected()
        mine = picked is not None and picked[1] == self.user
        self.load_btn.disabled = trash or picked is None
        self.rename_btn.disabled = trash or not mine
        self.delete_btn.disabled = trash or not mine
        self.restore_btn.disabled = not (trash and mine)
        self.restore_btn.visible = trash
        self.save_btn.disabled = trash

    async def _write(self, verb: str, call, *args, said, cleared):
        """``call(*args, user)`` off the event loop: "Not <verb>: <reason>" if the store refuses it, else
        ``said(its result)``, the ``cleared`` box emptied and the table refreshed."""
        try:
            out = await asyncio.to_thread(call, *args, self.user)
        except LibraryError as exc:
            self._say(f"Not {verb}: {exc}", "danger")
            return
        self._say(said(out))
        cleared.value = ""
        self.refresh()

    async def _change(self, verb: str, call, *args):
        picked = self._selected()
        if picked is None:
            return
        await self._write(verb, call, picked[0], *args, said=lambda _: f"Entry {picked[0]} {verb}.",
                          cleared=self.new_name)

    async def _rename(self, *_):
        await self._change("renamed", self.store.rename, self.new_name.value)

    async def _delete(self, *_):
        await self._change("moved to the trash", self.store.delete)

    async def _restore(self, *_):
        await self._change("restored", self.store.restore)

    async def _save(self, *_):
        st = self.state
        if st.scenario is None or st.result is None:
            self._say("Nothing to save yet: no result.", "warning")
            return
        await self._write("saved", self.store.save, self.name.value, self.note.value, st.scenario, st.result.summary,
                          said=lambda entry: f"Saved “{self.name.value.strip()}” (entry {entry}).", cleared=self.note)

    async def _load(self, *_):
        picked = self._selected()
        if picked is None:
            return
        entry_id = picked[0]
        try:
            meta, scn = await asyncio.to_thread(self.store.load, entry_id)
        except LibraryError as exc:
            self._say(str(exc), "danger")
            return
        self.state.load_scenario(scn, preset="custom", run=True,
                                 message=f"Loaded library entry “{meta['name']}” ({meta['created_utc']}).")
        self._say(f"Loaded “{meta['name']}”. Switch to the Single run tab to see it.")
