"""Garbage collection in the server process: no full collection may hold the event loop for long.

A full collection walks every object the process tracks, on the thread that happens to allocate,
here the event loop's, and no session of the server is answered meanwhile. With the imported
libraries (numpy, scipy, Bokeh, Panel, wispsim: ~190,000 objects) one took 0.4-0.5 s on a loaded
machine (benchmarks/bench_dashboard.py, longest `/liveness` answer), and every open session adds
~33,000 objects. So:

* the imported modules, which live as long as the process, are moved once, at the first import of
  this module (before any session's objects exist), to the permanent generation that collections
  skip (``gc.freeze``);
* so is each session's page once it is built (``page_built``): otherwise Python's rule (a full
  pass once the objects that survived the last one have grown by a quarter) ran one at nearly
  every page open, walking every open session, 100-250 ms each with a few open;
* what closed sessions leave (their reference cycles) is collected when the server has no session
  left, or once COLLECT_AFTER_CLOSED sessions closed since the last time (``session_closed``): the
  permanent generation is unfrozen, collected once and what is still alive frozen again, so memory
  levels off (benchmarks/load_test.py --rounds) at the price of one longer pause that often;
* Panel's own full collection a few seconds after sessions close is not run: it came on top.
"""

from __future__ import annotations

import gc

import panel.io.document

COLLECT_AFTER_CLOSED = 20

gc.freeze()
_open = 0
_closed_since = 0


def session_opened() -> None:
    global _open
    _open += 1


def page_built() -> None:
    """A session's page is complete: its objects live as long as the session (a no-op where no
    server session was opened, e.g. a test building the app)."""
    if _open:
        gc.freeze()


def session_closed(session_context) -> None:
    """Bokeh destroyed a session (``on_session_destroyed``)."""
    global _open, _closed_since
    _open = max(_open - 1, 0)
    _closed_since += 1
    if _open == 0 or _closed_since >= COLLECT_AFTER_CLOSED:
        gc.unfreeze()
        gc.collect()
        gc.freeze()
        _closed_since = 0


def _no_extra_collection():
    """Stands in for Panel's collection after closed sessions (panel.io.document, scheduled by
    name at each session's end)."""


panel.io.document._garbage_collect = _no_extra_collection
