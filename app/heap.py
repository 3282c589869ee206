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
* such a collection waits for a quiet moment, no page being built and no run under way in the
  process (QUIET_WAIT_S at most): it holds every session for 0.1-0.6 s, and then no one's page or
  result is delayed by it if it can be helped;
* Panel's own full collection a few seconds after sessions close is not run: it came on top.
"""

from __future__ import annotations

import asyncio
import gc
import time

import panel.io.document

from state import runs_in_flight

COLLECT_AFTER_CLOSED = 20
QUIET_WAIT_S = 5.0
QUIET_POLL_S = 0.1

gc.freeze()
_open = 0
_closed_since = 0
_building = 0
_waiting = False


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
    if (_open == 0 or _closed_since >= COLLECT_AFTER_CLOSED) and not _waiting:
        _closed_since = 0
        _collect_when_quiet(time.monotonic())


class building:
    """Context manager around the making of a part of a page (main.py)."""

    def __enter__(self):
        global _building
        _building += 1

    def __exit__(self, *exc):
        global _building
        _building -= 1


def _collect_when_quiet(since: float) -> None:
    """Collect now if there is no event loop (a test) or the process is quiet or has not been
    for QUIET_WAIT_S since ``since``; else look again shortly (one collection waits at a time)."""
    global _waiting
    try:
        loop = asyncio.get_running_loop()
    except RuntimeError:
        loop = None
    if loop is not None and (_building or runs_in_flight()) and time.monotonic() - since < QUIET_WAIT_S:
        _waiting = True
        loop.call_later(QUIET_POLL_S, _collect_when_quiet, since)
        return
    _waiting = False
    gc.unfreeze()
    gc.collect()
    gc.freeze()
