"""app/heap.py: a built page's objects are frozen out of the collector, and the cycles closed
sessions leave are collected once no session is left, or after a number of closed sessions."""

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
