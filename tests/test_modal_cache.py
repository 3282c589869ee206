"""The modal tables' cache (memory, then disk, then build): whatever path serves a request, the
table is the one ``build_tables`` computes afresh for the same boom, link length and mode count."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from wispsim import modal

BOOM = dict(rho=0.3644, EI=263.0, EJ=310.0, L=2.5, nu=4)


def same_table(a: modal.ModalTables, b: modal.ModalTables) -> bool:
    return all(np.array_equal(getattr(a, f.name), getattr(b, f.name)) for f in fields(modal.ModalTables))


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("WISPSIM_CACHE", str(tmp_path))
    monkeypatch.setattr(modal, "_MEMORY", type(modal._MEMORY)())
    return tmp_path


def no_build(*args, **kwargs):
    raise AssertionError("built again: the table on disk was not read")


def test_memory_then_disk_then_build_all_give_the_built_table(cache, monkeypatch):
    fresh = modal.build_tables(n_max=6, **BOOM)
    first = modal.tables(n_max=6, **BOOM)
    assert same_table(first, fresh)
    assert modal.tables(n_max=5, **BOOM) is first  # a cached table covering n_max serves it
    assert len(list(cache.glob("modal-*.npz"))) == 1
    modal._MEMORY.clear()
    monkeypatch.setattr(modal, "build_tables", no_build)
    from_disk = modal.tables(n_max=6, **BOOM)
    assert from_disk is not first and same_table(from_disk, fresh)
    assert type(from_disk.rho) is float and type(from_disk.nu) is int and type(from_disk.n_max) is int


def test_a_longer_chain_is_built_not_served_by_a_shorter_table(cache, monkeypatch):
    modal.tables(n_max=4, **BOOM)
    longer = modal.tables(n_max=7, **BOOM)
    assert longer.n_max == 7 and same_table(longer, modal.build_tables(n_max=7, **BOOM))
    modal._MEMORY.clear()
    monkeypatch.setattr(modal, "build_tables", no_build)
    assert same_table(modal.tables(n_max=7, **BOOM), longer)  # the file on disk now covers it too
    modal._MEMORY.clear()
    with pytest.raises(AssertionError, match="built again"):  # and no more
        modal.tables(n_max=8, **BOOM)


def test_another_boom_or_mode_count_is_another_table(cache):
    base = modal.tables(n_max=5, **BOOM)
    for change in ({"EJ": 400.0}, {"EI": 300.0}, {"rho": 0.5}, {"L": 2.0}, {"nu": 6}):
        other = modal.tables(n_max=5, **{**BOOM, **change})
        assert same_table(other, modal.build_tables(n_max=5, **{**BOOM, **change}))
        assert not same_table(other, base)


def test_a_damaged_file_is_rebuilt_and_an_unwritable_cache_still_serves(cache, monkeypatch):
    modal.tables(n_max=5, **BOOM)
    (path,) = cache.glob("modal-*.npz")
    path.write_bytes(b"not an npz file")
    modal._MEMORY.clear()
    assert same_table(modal.tables(n_max=5, **BOOM), modal.build_tables(n_max=5, **BOOM))
    blocked = cache / "blocked"
    blocked.write_text("a file where the cache folder should be")
    modal._MEMORY.clear()
    monkeypatch.setenv("WISPSIM_CACHE", str(blocked))
    assert same_table(modal.tables(n_max=5, **BOOM), modal.build_tables(n_max=5, **BOOM))


@pytest.mark.parametrize("off", ["off", "none", "OFF", ""])
def test_cache_off_writes_nothing(cache, monkeypatch, off):
    monkeypatch.setenv("WISPSIM_CACHE", off)
    assert same_table(modal.tables(n_max=3, **BOOM), modal.build_tables(n_max=3, **BOOM))
    assert modal._cache_dir() is None and not list(cache.iterdir())


def test_default_cache_folder_is_in_the_home_cache(monkeypatch, tmp_path):
    monkeypatch.delenv("WISPSIM_CACHE", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert modal._cache_dir() == tmp_path / ".cache" / "wispsim"


def test_memory_keeps_the_most_recent_tables(cache):
    lengths = [1.0 + 0.1 * k for k in range(modal._MEMORY_SLOTS + 2)]
    kept = modal.tables(n_max=2, **{**BOOM, "L": lengths[0]})
    for L in lengths[1:]:
        modal.tables(n_max=2, **{**BOOM, "L": lengths[0]})  # used again: stays
        modal.tables(n_max=2, **{**BOOM, "L": L})
    assert len(modal._MEMORY) == modal._MEMORY_SLOTS
    assert modal.tables(n_max=2, **{**BOOM, "L": lengths[0]}) is kept


def test_the_cache_folder_is_made_with_its_parents(cache, monkeypatch):
    nested = cache / "not" / "yet"
    monkeypatch.setenv("WISPSIM_CACHE", str(nested))
    modal.tables(n_max=2, **BOOM)
    assert len(list(nested.glob("modal-*.npz"))) == 1
