"""What the linear models share between scenarios (the step grid, ``Prepared.steps``,
``wispsim.step_grid``; the beam's constant matrices over the moving coordinates,
``_active_terms``): a scenario must get what it would get on its own, whatever was run before it."""

import dataclasses

import numpy as np
import pytest

import wispsim
from wispsim.inputs import ScenarioInputs
from wispsim.models import beam, chain
from wispsim.step_grid import StepGrid

BASE = {"model": "continuum"}
# each changes something the nodes depend on: the length's history, the output grid, an input's
# breakpoint or timescale, the modes' frequencies
VARIANTS = [
    {"deployment.t_max_s": 2000.0},
    {"deployment.v_max_m_s": 0.2},
    {"deployment.initial_length_m": 20.0},
    {"deployment.final_length_m": 120.0},
    {"deployment.hold_s": 100.0},
    {"deployment.operation": "retract", "deployment.initial_length_m": 150.0, "deployment.final_length_m": 15.0},
    {"deployment.profile": "smooth", "deployment.duration_s": 900.0},
    {"output.dt_s": 2.0},
    {"spin.kind": "spinup", "spin.rise_time_s": 200.3},
    {"spin.kind": "spinup", "spin.rise_time_s": 50.0},
    {"chain.modes": 6},
    {"boom.youngs_modulus_Pa": 1.5e11},
    {"boom.mass_per_length_kg_m": 0.5},
]
# pairs that differ in one thing only: with one mode per plane the first mode's rule sets the steps
PAIRS = [({}, v) for v in VARIANTS] + [({"chain.modes": 2}, {"chain.modes": 2, "boom.EJ_Nm2": 2.0e4})]


def _steps(overrides, fresh):
    if fresh:
        beam.SHARED_STEPS.clear()
    return beam.Prepared(ScenarioInputs(wispsim.preset("fig1").with_overrides({**BASE, **overrides}))).steps()


def _nodes(overrides, fresh):
    return _steps(overrides, fresh).nodes


def _chain_steps(overrides, fresh):
    if fresh:
        chain.SHARED_STEPS.clear()
    return chain.Prepared(ScenarioInputs(wispsim.preset("fig1").with_overrides(overrides))).steps()


def _same_grid(a, b) -> bool:
    return all(np.array_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(StepGrid))


@pytest.mark.parametrize("before, overrides", PAIRS, ids=lambda o: ",".join(o) or "fig1")
def test_steps_after_another_scenario_are_the_scenarios_own(before, overrides):
    alone = _steps(overrides, fresh=True)
    _steps(before, fresh=True)
    after = _steps(overrides, fresh=False)
    for field in dataclasses.fields(StepGrid):
        assert np.array_equal(getattr(after, field.name), getattr(alone, field.name)), field.name
    assert not np.array_equal(alone.nodes, _nodes(before, fresh=True))  # the change does change the nodes


FIXED = {"deployment.operation": "fixed", "deployment.final_length_m": 15.0}
# the chain's grid also depends on the link length (stages, switch times), and its step cap on the
# fastest kept mode's frequency where that binds (6 modes at L = 5 m)
CHAIN_PAIRS = [({}, v) for v in VARIANTS if not any(k.startswith(("chain.", "boom.")) for k in v)] + [
    ({}, {"chain.link_length_m": 3.0}), ({}, {"chain.modes": 6}),
    ({"chain.modes": 6}, {"chain.modes": 6, "boom.youngs_modulus_Pa": 1.5e11}),
    (FIXED, {**FIXED, "chain.link_length_m": 2.5})]  # the same nodes, other stages


@pytest.mark.parametrize("before, overrides", CHAIN_PAIRS, ids=lambda o: ",".join(o) or "fig1")
def test_the_chains_steps_after_another_scenario_are_the_scenarios_own(before, overrides):
    alone = _chain_steps(overrides, fresh=True)
    _chain_steps(before, fresh=True)
    assert _same_grid(_chain_steps(overrides, fresh=False), alone)
    assert not _same_grid(alone, _chain_steps(before, fresh=True))  # the change does change the grid


def test_the_chains_spin_rate_or_axis_reuses_its_steps():
    first = _chain_steps({}, fresh=True)
    assert _chain_steps({"spin.omega_rad_s": [0.01, 0.01, 0.0]}, fresh=False) is first
    assert _same_grid(first, _chain_steps({"spin.omega_rad_s": [0.01, 0.01, 0.0]}, fresh=True))


def test_a_change_of_spin_rate_or_axis_reuses_the_nodes():
    first = _nodes({}, fresh=True)
    for omega in ([0.03, 0.0, 0.0], [0.01, 0.01, 0.0]):
        assert _nodes({"spin.omega_rad_s": omega}, fresh=False) is first
    assert np.array_equal(first, _nodes({"spin.omega_rad_s": [0.01, 0.01, 0.0]}, fresh=True))


def test_steps_are_read_only():
    steps = _steps({}, fresh=True)
    arrays = [getattr(steps, f.name) for f in dataclasses.fields(StepGrid) if getattr(steps, f.name) is not None]
    assert len(arrays) == 6
    for array in arrays:
        with pytest.raises(ValueError):
            array[0] = 1


# each changes one of the constant matrices' inputs: damping (one value, per mode), exit offset,
# stiffness of either plane, mass, which coordinates move (the spin's axis)
MATRIX_CHANGES = [{"chain.damping_ratio": 0.01}, {"chain.damping_ratio": [0.05, 0.05, 0.02, 0.02]},
                  {"chain.exit_offset_m": 1.0}, {"boom.EI_Nm2": 3.0e4}, {"boom.EJ_Nm2": 3.0e4},
                  {"boom.mass_per_length_kg_m": 0.5}, {"spin.omega_rad_s": [0.0, 0.0175, 0.0]},
                  {"spin.omega_rad_s": [0.0175, 0.0, 0.005]}]


def _beam(overrides):
    sc = wispsim.preset("fig2").with_overrides({"model": "continuum", "deployment.hold_s": 0.0,
                                                "deployment.final_length_m": 40.0, **overrides})
    return beam.simulate(ScenarioInputs(sc))


@pytest.mark.parametrize("overrides", MATRIX_CHANGES, ids=lambda o: ",".join(o))
def test_a_run_after_another_scenario_is_the_runs_own(overrides):
    beam._active_terms.cache_clear()
    alone = _beam(overrides)
    beam._active_terms.cache_clear()
    base = _beam({})
    after = _beam(overrides)
    for field in ("tip_x", "tip_y", "root_moment"):
        assert np.array_equal(getattr(after, field), getattr(alone, field)), field
    assert not np.array_equal(alone.root_moment, base.root_moment)  # the change does change the answer


def test_threads_sharing_the_nodes_get_their_own(monkeypatch):
    """The dashboard solves in several threads: with room for two sets of nodes and eight
    deployments in turn, every thread's nodes are its scenario's own."""
    from concurrent.futures import ThreadPoolExecutor

    monkeypatch.setattr(beam.SHARED_STEPS, "kept", 2)
    changes = [{"deployment.hold_s": float(hold)} for hold in range(100, 900, 100)]
    own = [_nodes(c, fresh=True).copy() for c in changes]
    beam.SHARED_STEPS.clear()
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda k: _nodes(changes[k % 8], fresh=False).copy(), range(64)))
    assert all(np.array_equal(g, own[k % 8]) for k, g in enumerate(got))
    assert len(beam.SHARED_STEPS) <= 2
