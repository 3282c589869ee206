"""Parts of a session's page made in a worker thread, so that the server's event loop answers every
other session meanwhile (main.py builds each page in parts)."""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import contextvars
import threading
import weakref

import panel as pn
from panel.io.state import set_curdoc

import heap

# a thread of its own: in the pool of asyncio.to_thread, 20 pages opening at once would make the
# runs' solver steps (state.py) wait for a free thread. A part takes it before it holds its
# session's runs, not while it is queued. One, not two: the parts are Python, so two builders
# shared the interpreter lock three ways with the event loop, which then had a third of it for every
# session's updates instead of half, and each part held its session's document twice as long
NO_THREAD = -1
_builder = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="wispsim-page")
_idle = weakref.WeakKeyDictionary()  # document -> asyncio.Event, set while no part of its page is being built


class _Turns:
    """The builder thread, taken in turn: an urgent part (of a page being opened, or a tab shown for
    the first time) before any part below the fold queued earlier, otherwise first come first served.
    A page opening while other pages' parts below the fold were queued waited behind all of them
    (benchmarks/load_test.py: 1-2 s for its plots at the end of the 20 opens)."""

    def __init__(self):
        self._busy = False
        self._queues = ([], [])  # the urgent waiters, then the others

    @contextlib.asynccontextmanager
    async def take(self, urgent: bool):
        if self._busy:
            waiter = asyncio.get_running_loop().create_future()
            queue = self._queues[0 if urgent else 1]
            queue.append(waiter)
            try:
                await waiter
            except asyncio.CancelledError:
                if waiter in queue:
                    queue.remove(waiter)
                elif not waiter.cancelled():  # handed the turn as it was cancelled: pass it on
                    self._pass()
                raise
        self._busy = True
        try:
            yield
        finally:
            self._pass()

    def _pass(self):
        for queue in self._queues:
            while queue:
                waiter = queue.pop(0)
                if not waiter.done():
                    waiter.set_result(None)  # the turn is handed over: still busy
                    return
        self._busy = False


_turns = _Turns()


def idle_event(doc) -> asyncio.Event:
    if doc not in _idle:
        _idle[doc] = asyncio.Event()
        _idle[doc].set()
    return _idle[doc]


async def off_loop(doc, step):
    """Run ``step`` (a part of the page) in a worker thread, holding the session's document lock
    (a Bokeh session callback) and its events: the loop meanwhile answers every other session, the
    GIL passing between the threads every millisecond (gil.py), instead of waiting for the part's
    models to be made (90-150 ms of CPU each, stretched 2-3x on a loaded machine). Nothing else may
    change the document's models meanwhile: the browser's messages wait for the lock, and Panel
    defers to the loop, after the part, any change made from another thread than the document's;
    so the thread is made the document's for that time, and counted as connected,
    which Panel otherwise requires before it changes models directly (the events are held and
    sent from the loop after the part, as patches if the browser has pulled the page). The held
    events are released on the loop: Bokeh's current-document stack is global, not per thread.
    The session's runs wait for the part too (``AppState.ready``): with parts below the fold not
    holding them, Panel logged updates made from the loop while the part's thread owned the
    document (benchmarks/load_test.py, 5-40 errors in some runs)."""
    async with _turns.take(urgent=True):
        await _part(doc, step)


async def builder_then_document(doc, step, urgent: bool = False) -> None:
    """``off_loop`` for a part scheduled outside the session's callbacks: it takes the builder
    thread first and the session's document (its lock) after, so that the session's messages, a
    user's edit among them, do not wait behind the parts of other sessions queued for the thread
    (benchmarks/load_test.py: edits handled up to 3.6 s after they were sent, each behind its
    session's part queued with the document held). ``urgent``: ahead of the parts below the fold
    (``_Turns``). Nothing if the session went away."""
    async with _turns.take(urgent):
        with set_curdoc(doc):
            await doc.session_context.with_locked_document(lambda _: _part(doc, step))


async def _part(doc, step):
    def work():
        pn.state._thread_id_[doc] = threading.get_ident()
        pn.state._connected[doc] = True
        with set_curdoc(doc):
            step()

    owner, connected = pn.state._thread_id_.get(doc), pn.state._connected.get(doc)
    idle = idle_event(doc)
    idle.clear()
    doc.hold("combine")
    # no thread's until the worker takes it: from here Panel defers the loop's changes too
    pn.state._thread_id_[doc] = NO_THREAD
    try:
        with heap.building():
            await asyncio.get_running_loop().run_in_executor(_builder, contextvars.copy_context().run, work)
    finally:
        pn.state._thread_id_[doc] = owner
        if connected is None:
            pn.state._connected.pop(doc, None)
        else:
            pn.state._connected[doc] = connected
        doc.unhold()
        idle.set()
