"""Garbage collection in the server process: no full collection may hold the event loop for long.

A full collection walks every object the process tracks, on the thread that happens to allocate,
here the event loop's, and no session of the server is answered meanwhile. With the imported
libraries (numpy, scipy, Bokeh, Panel, wispsim: ~190,000 objects) one took 0.4-0.5 s on a loaded
machine (benchmarks/bench_dashboard.py, longest `/liveness` answer), and every open session adds
~33,000 objects. So:

* the imported modules, which live as long as the process, are moved once, at the first import of
  this module (before any session's objects exist), to the permanent generation that collections
  skip (``gc.freeze``);
* Panel's own full collection a few seconds after sessions close is not run: it came on top of
  Python's collector, which frees closed sessions' cycles on its usual rule (a full pass once the
  objects that survived the last one have grown by a quarter), so memory still levels off
  (benchmarks/load_test.py --rounds).
"""

from __future__ import annotations

import gc

import panel.io.document

gc.freeze()


def _no_extra_collection():
    """Stands in for Panel's collection after closed sessions (panel.io.document, scheduled by
    name at each session's end)."""


panel.io.document._garbage_collect = _no_extra_collection
