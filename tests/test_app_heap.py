"""app/heap.py: a built page's objects are frozen out of the collector, and the cycles closed
sessions leave are collected once no session is left, or after a number of closed sessions, at a
moment when no page is being built (or after waiting a while)."""

import asyncio
import gc
import sys
import weakref
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "app"))
import heap  # noqa: E402


class _Node:
    pass


def _frozen_cycle():
    """A reference cycle (as a closed session's document leaves), frozen with the page; its weak reference."""
    node = _Node()
    node.me = node
    heap.page_built()
    return weakref.ref(node)


@pytest.fixture
def fresh(monkeypatch):
    monkeypatch.setattr(heap, "_open", 0)
    monkeypatch.setattr(heap, "_closed_since", 0)
    monkeypatch.setattr(heap, "_waiting", False)
    yield
    gc.unfreeze()  # leave the test process's collector as it was
    gc.collect()


def test_a_closed_sessions_cycle_waits_for_the_last_session_to_close(fresh):
    heap.session_opened()
    heap.session_opened()
    ref = _frozen_cycle()
    gc.collect()
    assert ref() is not None  # frozen: a full collection skips it
    heap.session_closed(None)
    gc.collect()
    assert ref() is not None  # one session still open: not yet
    heap.session_closed(None)
    assert ref() is None


def test_with_sessions_always_open_cycles_are_collected_every_so_many_closed(fresh):
    heap.session_opened()  # stays open
    for _ in range(heap.COLLECT_AFTER_CLOSED - 1):
        heap.session_opened()
    ref = _frozen_cycle()
    for _ in range(heap.COLLECT_AFTER_CLOSED - 1):
        heap.session_closed(None)
    assert ref() is not None
    heap.session_opened()
    heap.session_closed(None)
    assert ref() is None and heap._open == 1


def test_without_a_server_session_nothing_is_frozen(fresh):
    node = _Node()
    node.me = node
    ref = weakref.ref(node)
    heap.page_built()  # a test building the app: no session was opened
    del node
    gc.collect()
    assert ref() is None


def test_on_the_server_a_due_collection_waits_while_a_page_is_being_built(fresh):
    async def closed_while_building():
        heap.session_opened()
        ref = _frozen_cycle()
        with heap.building():
            heap.session_closed(None)  # due: the last session closed
            await asyncio.sleep(3 * heap.QUIET_POLL_S)
            kept = ref() is not None
        await asyncio.sleep(3 * heap.QUIET_POLL_S)  # the poll due before this sleep ends collects
        return kept, ref() is None

    assert asyncio.run(closed_while_building()) == (True, True)


def test_on_the_server_a_due_collection_waits_at_most_quiet_wait_s(fresh, monkeypatch):
    monkeypatch.setattr(heap, "QUIET_WAIT_S", 2 * heap.QUIET_POLL_S)

    async def closed_while_always_building():
        heap.session_opened()
        ref = _frozen_cycle()
        with heap.building():
            heap.session_closed(None)
            await asyncio.sleep(6 * heap.QUIET_POLL_S)
            return ref() is None

    assert asyncio.run(closed_while_always_building())
