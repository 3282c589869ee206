"""A small store of read-only results that runs share (e.g. a step grid that depends on the
deployment and the output grid only, the same for every spin): the oldest dropped first, safe
across the dashboard's solver threads."""

from __future__ import annotations

import threading


class SharedStore:
    """Values by key, at most ``kept`` of them (the oldest dropped first)."""

    def __init__(self, kept: int):
        self.kept = kept
        self._items: dict = {}
        self._lock = threading.Lock()

    def get(self, key, make):
        """The value kept for ``key``, or ``make()``'s, then kept."""
        value = self._items.get(key)
        if value is None:
            value = make()
            with self._lock:  # an eviction racing an insert could raise
                while len(self._items) >= self.kept:
                    del self._items[next(iter(self._items))]
                self._items[key] = value
        return value

    def clear(self) -> None:
        with self._lock:
            self._items.clear()

    def __len__(self) -> int:
        return len(self._items)
