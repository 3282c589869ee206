"""wispsim.shared.SharedStore: the store of read-only results that runs share."""

from wispsim.shared import SharedStore


def test_the_store_keeps_at_most_its_size_and_drops_the_oldest_first():
    made = []

    def make(key):
        made.append(key)
        return key * 10

    store = SharedStore(2)
    assert [store.get(k, lambda k=k: make(k)) for k in (1, 2, 1)] == [10, 20, 10]
    assert made == [1, 2] and len(store) == 2  # the kept value, make not called again
    assert store.get(3, lambda: make(3)) == 30
    assert len(store) == 2 and made == [1, 2, 3]
    assert store.get(2, lambda: make(2)) == 20 and made == [1, 2, 3]  # 2 kept, 1 (the oldest) dropped
    assert store.get(1, lambda: make(1)) == 10 and made == [1, 2, 3, 1]
    store.clear()
    assert len(store) == 0
    assert store.get(2, lambda: make(2)) == 20 and made == [1, 2, 3, 1, 2]
