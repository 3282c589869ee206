"""A session counts as connected, for Panel, from the moment its browser pulls the document.

Panel (1.9.4) drops the model changes made under ``hold`` while a session is not yet connected,
since the document "is serialized in full once the session connects" (panel.io.document), but it
marks the session connected only when the browser reports the document rendered (Bokeh's
DocumentReady, up to seconds after the pull). A change in between, such as a part of the page
built in its own turn of the event loop (main.py) or the first update of a run, never reached that
browser: cards missing from the sidebar, and bokeh.client sessions of benchmarks/load_test.py
failing on patches that name models they never received. From the pull on, every change goes out
as a patch after the pulled document, which already holds the changes made before it.
"""

from __future__ import annotations

from bokeh.server.session import ServerSession, _needs_document_lock
from panel.io.state import state


def _install():
    if getattr(ServerSession._handle_pull, "wispsim_connects", False):
        return
    pull = ServerSession._handle_pull.__wrapped__  # the method inside Bokeh's document-lock wrapper

    def handle_pull(self, message, connection):
        state._connected[self.document] = True
        return pull(self, message, connection)

    ServerSession._handle_pull = _needs_document_lock(handle_pull)
    ServerSession._handle_pull.wispsim_connects = True


_install()
