"""The entry points of ``wispsim.simulate``: a streamed run is the run, window by window, with the
same summary extras (a chain's run carries the continuous beam's peaks, other models do not), and
compute times are the elapsed times measured around the calls."""

from __future__ import annotations

import time
from dataclasses import fields

import numpy as np
import pytest

import wispsim
from wispsim.result import Result

BEAM_KEYS = ("beam_peak_tip_deflection_m", "beam_peak_root_moment_Nm")


def short(model: str = "linear") -> wispsim.Scenario:
    return wispsim.Scenario.from_dict({
        "model": model, "chain": {"link_length_m": 2.5},
        "spin": {"kind": "constant", "omega_rad_s": [0.01, 0.0, 0.002]},
        "deployment": {"operation": "extrude", "initial_length_m": 10.0, "final_length_m": 20.0,
                       "profile": "smooth", "duration_s": 60.0, "hold_s": 20.0}})


def test_two_windows_join_to_the_run():
    sc = short()
    full = wispsim.simulate(sc)
    parts = [part for _, part in wispsim.simulate_stream(sc, chunk_points=len(full.t) // 2 + 1)]
    assert len(parts) == 2 and parts[0].t[-1] < parts[1].t[0]
    joined = wispsim.concat_results(parts)
    assert np.array_equal(joined.t, full.t)
    for name in ("tip_x", "tip_y", "root_moment"):
        np.testing.assert_allclose(getattr(joined, name), getattr(full, name), rtol=0,
                                   atol=1e-12 * np.abs(getattr(full, name)).max())


@pytest.mark.parametrize("model", ["linear", "continuum"])
def test_the_joined_windows_are_the_run_in_every_field(model):
    sc = short(model)
    full = wispsim.simulate(sc)
    parts = [part for _, part in wispsim.simulate_stream(sc, chunk_points=25)]
    assert len(parts) > 2
    joined = wispsim.concat_results(parts)
    for f in fields(Result):
        a, b = getattr(joined, f.name), getattr(full, f.name)
        if f.name == "compute_time_s":
            assert a == parts[-1].compute_time_s
        elif f.name == "scenario":
            assert a is parts[0].scenario and a.to_dict() == b.to_dict()
        elif isinstance(b, np.ndarray):
            assert a.shape == b.shape, f.name
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(np.nanmax(np.abs(b), initial=0.0), 1e-300),
                                       err_msg=f.name)
        else:
            assert a == b, f.name
    assert (joined.slope is None) == (model == "linear")


@pytest.mark.parametrize("model", ["linear", "continuum"])
def test_only_a_chain_carries_the_beams_peaks(model):
    sc = short(model)
    full = wispsim.simulate(sc)
    parts = [part for _, part in wispsim.simulate_stream(sc, chunk_points=60)]
    if model == "linear":
        beam = wispsim.simulate(sc.with_overrides({"model": "continuum"})).summary
        want = {"beam_peak_tip_deflection_m": beam["peak_tip_deflection_m"],
                "beam_peak_root_moment_Nm": beam["peak_root_moment_Nm"]}
        assert {k: full.summary_extra[k] for k in BEAM_KEYS} == want
        assert all({k: p.summary_extra[k] for k in BEAM_KEYS} == want for p in parts)
    else:
        assert not any(k in p.summary_extra for p in [full, *parts] for k in BEAM_KEYS)


def test_compute_times_are_the_elapsed_times():
    sc = short()
    start = time.perf_counter()
    r = wispsim.simulate(sc)
    assert 0 < r.compute_time_s <= time.perf_counter() - start
    start, seen = time.perf_counter(), []
    for _, part in wispsim.simulate_stream(sc, chunk_points=60):
        assert 0 < part.compute_time_s <= time.perf_counter() - start
        seen.append(part.compute_time_s)
    assert len(seen) > 1 and seen == sorted(seen)
