"""The fast paths integrate only the bending planes that can move (``ScenarioInputs.moving_planes``);
the reference paths integrate every coordinate, so they check that the planes left out stay at
rest and that nothing that moves is left out."""

import math

import numpy as np
import pytest

import wispsim
from wispsim.inputs import ScenarioInputs

DEG = math.pi / 180


def _short(model, spin):
    return wispsim.Scenario.from_dict({
        "model": model, "spin": spin, "chain": {"modes": 2, "link_length_m": 5.0, "exit_offset_m": 1.0},
        "deployment": {"operation": "extrude", "initial_length_m": 15.0, "final_length_m": 30.0,
                       "profile": "smooth", "duration_s": 150.0, "hold_s": 20.0}})


@pytest.mark.parametrize("model", ["linear", "continuum"])
@pytest.mark.parametrize("axis, still", [(0, "tip_x"), (1, "tip_y")])
def test_the_plane_left_out_stays_at_rest_and_the_other_matches_the_reference(model, axis, still):
    omega = [0.0, 0.0, 0.0]
    omega[axis] = DEG
    sc = _short(model, {"kind": "constant", "omega_rad_s": omega})
    assert ScenarioInputs(sc).moving_planes() == ((False, True) if axis == 0 else (True, False))
    fast, ref = wispsim.simulate(sc), wispsim.simulate(sc, method="reference")
    moving = "tip_y" if still == "tip_x" else "tip_x"
    assert np.all(getattr(fast, still) == 0.0) and np.abs(getattr(ref, still)).max() == 0.0
    assert np.abs(getattr(ref, moving)).max() > 1e-3
    # the fast path's bar is 1e-4 of the peak; measured: chain 6.1e-5 (x or y) / 8.2e-5 (M), beam
    # 8.7e-6 / 9.8e-6 (with 4 rad of the first mode per step, as before the first-mode rule: 1.1e-3)
    allowed = 1e-4 if model == "linear" else 3e-5
    for name in (moving, "root_moment"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert np.abs(a - b).max() < allowed * np.abs(b).max(), name


def test_any_spin_about_the_boom_or_two_normal_components_moves_both_planes():
    table = {"kind": "table", "table_t_s": [0.0, 10.0, 20.0],
             "table_omega_rad_s": [[DEG, 0.0, 0.0], [DEG, 0.0, 1e-6], [DEG, 0.0, 0.0]]}
    assert ScenarioInputs(_short("linear", table)).moving_planes() == (True, True)
    for omega in ([DEG, 0.0, 1e-9], [DEG, 1e-9, 0.0]):
        assert ScenarioInputs(_short("linear", {"kind": "constant", "omega_rad_s": omega})).moving_planes() == (True, True)
    assert ScenarioInputs(_short("linear", {"kind": "spinup", "omega_rad_s": [0.0, DEG, 0.0],
                                            "rise_time_s": 30.0})).moving_planes() == (True, False)



def test_a_table_the_spin_does_not_use_moves_no_plane():
    """A constant spin or a spin-up may carry table fields it does not use (the validator keeps them,
    e.g. from an edit that switched kinds): only the spin that is used decides which planes move."""
    table = {"table_t_s": [0.0, 10.0], "table_omega_rad_s": [[0.0, 0.0, 0.1], [0.0, 0.1, 0.0]]}
    for spin in ({"kind": "constant", "omega_rad_s": [DEG, 0.0, 0.0]},
                 {"kind": "spinup", "omega_rad_s": [DEG, 0.0, 0.0], "rise_time_s": 30.0}):
        inputs = ScenarioInputs(_short("linear", {**spin, **table}))
        assert inputs.spin.table_omega.size == 6 and inputs.moving_planes() == (False, True)

@pytest.mark.parametrize("model", ["linear", "continuum"])
def test_without_spin_no_plane_moves_and_the_boom_stays_straight(model):
    sc = _short(model, {"kind": "constant", "omega_rad_s": [0.0, 0.0, 0.0]})
    assert ScenarioInputs(sc).moving_planes() == (False, False)
    for r in (wispsim.simulate(sc), wispsim.concat_results([p for _, p in wispsim.simulate_stream(sc, 20)])):
        assert r.q.shape == (len(r.t), 2) and not np.any(r.q) and not np.any(r.root_moment)


@pytest.mark.parametrize("spin, settled", [
    ({"kind": "constant", "omega_rad_s": [DEG, 0.0, 0.0]}, 0.0),
    ({"kind": "spinup", "omega_rad_s": [DEG, 0.5 * DEG, 0.0], "rise_time_s": 300.0}, 300.0),
    ({"kind": "table", "table_t_s": [0.0, 100.0, 400.0], "omega_rad_s": [0.0, DEG, 0.0],
      "table_omega_rad_s": [[0.0, 0.0, 0.0], [DEG, 0.0, 0.0], [0.0, DEG, 0.0]]}, 400.0)])
@pytest.mark.parametrize("operation", ["extrude", "fixed"])
def test_steady_from_is_where_every_input_stops_changing(spin, settled, operation):
    """Every time function is constant after ``steady_from`` (the beam's fast path computes the steps
    that start there once per step length), and not just before it."""
    sc = _short("continuum", spin).with_overrides({"deployment.operation": operation})
    inputs = ScenarioInputs(sc)
    end = 150.0 if operation == "extrude" else 0.0
    assert inputs.steady_from == max(settled, end)
    after = inputs.steady_from + np.array([1e-9, 1.0, 17.0, 500.0])
    before = inputs.steady_from - np.array([0.0, 5.0]) - 1e-9

    def functions(t):
        omega, omega_dot = inputs.base_motion(t)
        return np.column_stack([omega, omega_dot] + [np.asarray(x) for x in inputs.length(t)])

    assert np.all(functions(after) == functions(after[:1]))
    if inputs.steady_from > 0:
        assert np.any(functions(before[1:]) != functions(after[:1]))
