"""Team library UI: save the current scenario with a name and note; list and load saved entries.

The store is ``library_store.LibraryStore`` (SQLite, shared by every session of the server). The
list refreshes after a save and every few seconds when another session has saved something.
"""

from __future__ import annotations

import asyncio
import html

import pandas as pd
import panel as pn
from panel.io.state import set_curdoc

from library_store import LibraryError, LibraryStore  # a sibling module: app/ is on sys.path (main.py)

COLUMNS = ["id", "name", "note", "saved (UTC)", "peak M (N·m)", "% allowable", "peak tip (m)"]
REFRESH_MS = 5000


def _frame(rows: list[dict]) -> pd.DataFrame:
    data = [{"id": r["id"], "name": r["name"], "note": r["note"],
             "saved (UTC)": (r["created_utc"] or "").replace("T", " ").replace("+00:00", ""),
             "peak M (N·m)": r["peak_root_moment_Nm"],
             "% allowable": None if r["root_moment_ratio"] is None else 100 * r["root_moment_ratio"],
             "peak tip (m)": r["peak_tip_deflection_m"]} for r in rows]
    return pd.DataFrame(data, columns=COLUMNS)


class LibraryView:
    def __init__(self, state, store: LibraryStore | None = None):
        self.state = state
        self.store = store or LibraryStore()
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
        self.status = pn.pane.Alert("", alert_type="light", visible=False, sizing_mode="stretch_width",
                                    css_classes=["ws-lib-status"])
        self.table = pn.widgets.Tabulator(
            _frame([]), show_index=False, selectable=1, disabled=True, height=330, sizing_mode="stretch_width",
            layout="fit_data_stretch", pagination=None, hidden_columns=["id"], css_classes=["ws-lib-table"],
            formatters={"name": {"type": "plaintext"}, "note": {"type": "plaintext"},  # escapes user text
                        "peak M (N·m)": {"type": "money", "precision": 3, "symbol": ""},
                        "% allowable": {"type": "money", "precision": 1, "symbol": ""},
                        "peak tip (m)": {"type": "money", "precision": 4, "symbol": ""}},
        )
        self.save_btn.on_click(self._save)
        self.load_btn.on_click(self._load)
        self.refresh_btn.on_click(lambda *_: self.refresh())
        self.table.param.watch(lambda e: setattr(self.load_btn, "disabled", not e.new), "selection")
        self._revision = None
        self.refresh()
        self.panel = pn.Column(
            pn.pane.Markdown("### Team library\nEveryone on this server shares these entries "
                             f"(SQLite: `{self.store.path}`)."),
            pn.Row(pn.Column(self.name, self.note, pn.Row(self.save_btn), width=330),
                   pn.Column(pn.Row(self.load_btn, self.refresh_btn), self.table, sizing_mode="stretch_width"),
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

        task = asyncio.ensure_future(poll())
        doc.on_session_destroyed(lambda _ctx: task.cancel())

    def _say(self, text, kind="success"):
        self.status.object, self.status.alert_type, self.status.visible = html.escape(text), kind, bool(text)

    def refresh(self):
        try:
            rows = self.store.list()
            self._revision = self.store.revision()
        except LibraryError as exc:
            self._say(str(exc), "danger")
            return
        self.table.value = _frame(rows)

    async def _save(self, *_):
        st = self.state
        if st.scenario is None or st.result is None:
            self._say("Nothing to save yet: no result.", "warning")
            return
        try:
            entry = await asyncio.to_thread(self.store.save, self.name.value, self.note.value, st.scenario,
                                            st.result.summary)
        except LibraryError as exc:
            self._say(f"Not saved: {exc}", "danger")
            return
        self._say(f"Saved “{self.name.value.strip()}” (entry {entry}).")
        self.note.value = ""
        self.refresh()

    async def _load(self, *_):
        sel = self.table.selection
        if not sel:
            return
        df = self.table.value
        entry_id = int(df.iloc[sel[0]]["id"])
        try:
            meta, scn = await asyncio.to_thread(self.store.load, entry_id)
        except LibraryError as exc:
            self._say(str(exc), "danger")
            return
        self.state.load_scenario(scn, preset="custom", run=True,
                                 message=f"Loaded library entry “{meta['name']}” ({meta['created_utc']}).")
        self._say(f"Loaded “{meta['name']}”. Switch to the Single run tab to see it.")
