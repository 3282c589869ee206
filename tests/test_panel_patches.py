"""Panel's queued websocket writes all reach the socket, and a page's serialization is Bokeh's own
(app/panel_patches.py).

The interleaving that lost about one ω₁ update in 200-500 in benchmarks/load_test.py, replayed
step by step on Panel's own write path: a queued message's write completes, and in the same turn
of the event loop another message is queued; the first write task resumes first. Panel 1.9.4 as
shipped sends the first message only (``test_panel_as_shipped_...`` shows the defect is still there,
so the correction is still needed); corrected, both arrive.
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
from pathlib import Path

import panel.io.document as panel_document
from bokeh.document import Document
from bokeh.document.events import ModelChangedEvent
from bokeh.models import Div
from bokeh.protocol import Protocol

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "app"))
import panel_patches  # noqa: E402


class ScriptedSocket:
    """A websocket whose writes complete when the test says so; keeps what was written."""

    def __init__(self):
        self.sent: list[str] = []
        self.unfinished: list[asyncio.Future] = []


def _write(conn, events=None, msg=None):
    # Panel's hook for sockets other than Tornado's (panel.io.document.extra_socket_handlers)
    if msg is None:
        msg = conn.protocol.create("PATCH-DOC", events)
    conn._socket.sent.append(msg.content_json)
    done = asyncio.get_running_loop().create_future()
    conn._socket.unfinished.append(done)
    return [done]


class Connection:
    def __init__(self):
        self.protocol = Protocol()
        self._socket = ScriptedSocket()


async def _two_messages_second_queued_as_first_write_completes() -> list[str]:
    doc, div = Document(), Div(text="")
    doc.add_root(div)
    conn = Connection()
    panel_document.extra_socket_handlers[ScriptedSocket] = _write
    try:
        panel_document.schedule_write_events(doc, [conn], [ModelChangedEvent(doc, div, "text", "first")])
        for _ in range(5):  # the first task writes and awaits its write
            await asyncio.sleep(0)
        assert len(conn._socket.sent) == 1 and doc in panel_document._WRITE_BLOCK
        conn._socket.unfinished.pop().set_result(None)  # the write completes ...
        # ... and, before the task resumes, the session's next change meets the block: queued
        panel_document.schedule_write_events(doc, [conn], [ModelChangedEvent(doc, div, "text", "second")])
        for _ in range(50):  # let every task run to its end, completing each write at once
            await asyncio.sleep(0)
            while conn._socket.unfinished:
                conn._socket.unfinished.pop().set_result(None)
        return conn._socket.sent
    finally:
        del panel_document.extra_socket_handlers[ScriptedSocket]
        panel_document._WRITE_MSGS.pop(doc, None)
        panel_document._WRITE_BLOCK.pop(doc, None)


def _shipped_dispatch():
    """Panel's own task, also when an app import in this process has installed the fix."""
    return getattr(panel_document._dispatch_msgs, "__wrapped__", panel_document._dispatch_msgs)


def test_panel_as_shipped_leaves_the_second_message_queued(monkeypatch):
    monkeypatch.setattr(panel_document, "_dispatch_msgs", _shipped_dispatch())
    sent = asyncio.run(_two_messages_second_queued_as_first_write_completes())
    assert len(sent) == 1 and '"first"' in sent[0]


def test_with_the_fix_both_messages_are_written_in_order(monkeypatch):
    monkeypatch.setattr(panel_document, "_dispatch_msgs", _shipped_dispatch())
    panel_patches._queued_writes_always_sent()
    panel_patches._queued_writes_always_sent()  # once only: a second call does not wrap the wrapper
    assert panel_document._dispatch_msgs.wispsim_checks_queue
    sent = asyncio.run(_two_messages_second_queued_as_first_write_completes())
    assert len(sent) == 2 and '"first"' in sent[0] and '"second"' in sent[1]


def test_the_app_applies_the_correction():
    """In a fresh interpreter (here panel_patches is imported already): app/main.py applies it."""
    app = Path(__file__).resolve().parent.parent / "app"
    code = ("import importlib.util, sys\n"
            f"spec = importlib.util.spec_from_file_location('wispsim_app_main', {str(app / 'main.py')!r})\n"
            "spec.loader.exec_module(importlib.util.module_from_spec(spec))\n"
            "import panel.io.document as d\n"
            "sys.exit(0 if getattr(d._dispatch_msgs, 'wispsim_checks_queue', False) else 3)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


def test_a_pages_pull_is_the_message_bokeh_itself_makes(monkeypatch):
    """The whole dashboard page, serialized as the browser's pull: the same message with Bokeh's
    own property query (only the ids Bokeh gives the binary buffers differ between any two)."""
    import re

    from bokeh.core.has_props import HasProps
    from panel.io.state import set_curdoc

    import test_app_main

    main = test_app_main.load_main()
    doc = Document()
    with set_curdoc(doc):
        main.create_app().server_doc(doc)

    def pull():
        msg = Protocol().create("PULL-DOC-REPLY", "request", doc)
        return re.sub(r'"p\d+"', '"id"', msg.content_json), [b.to_bytes() for b in msg.buffers]

    patched = HasProps.query_properties_with_values
    ours = pull()
    monkeypatch.setattr(HasProps, "query_properties_with_values", patched.bokeh_original)
    theirs = pull()
    assert len(doc.models) > 250 and '"ColumnDataSource"' in ours[0]
    assert ours == theirs
