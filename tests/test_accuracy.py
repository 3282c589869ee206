"""Fast path (Magnus) against the tight reference path (DOP853, rtol 1e-10): the documented accuracy bar,
1e-4 of each peak, for every paper preset and for random scenarios."""

import re

import numpy as np
import pytest

import wispsim

SIGNALS = ("tip_x", "tip_y", "root_moment")


def deviations(scenario):
    fast = wispsim.simulate(scenario)
    ref = wispsim.simulate(scenario, method="reference")
    assert (fast.model, fast.method, ref.model, ref.method) == ("linear", "fast", "linear", "reference")
    out = {}
    for name in SIGNALS:
        a, b = getattr(fast, name), getattr(ref, name)
        peak = np.abs(b).max()
        out[name] = (abs(np.abs(a).max() - peak), np.abs(a - b).max(), peak)
    return out


@pytest.mark.parametrize("name", ["fig1", "fig2", "fig4", "fig5", "fig6"])
def test_fast_path_matches_reference_on_presets(name):
    for signal, (peak_error, max_error, peak) in deviations(wispsim.preset(name)).items():
        assert peak_error <= 1e-4 * peak + 1e-15, (signal, peak_error, peak)
        assert max_error <= 1e-4 * peak + 1e-15, (signal, max_error, peak)


def random_scenarios(count, seed=7):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        op = rng.choice(["extrude", "retract", "fixed"])
        short, long_ = sorted(rng.uniform(10, 40, size=2) + [0, 5])
        yield wispsim.Scenario.from_dict({
            "chain": {"link_length_m": float(rng.uniform(1.5, 4)), "modes": int(rng.choice([2, 4])),
                      "damping_ratio": float(rng.uniform(0, 0.1)), "exit_offset_m": float(rng.uniform(0, 2))},
            "spin": {"kind": str(rng.choice(["constant", "spinup"])), "omega_rad_s": list(rng.uniform(-0.03, 0.03, 3)),
                     "rise_time_s": float(rng.uniform(20, 100))},
            "deployment": {"operation": str(op), "initial_length_m": float(short if op == "extrude" else long_),
                           "final_length_m": float(long_ if op == "extrude" else short),
                           "profile": str(rng.choice(["paper", "smooth"])), "duration_s": float(rng.uniform(100, 300)),
                           "hold_s": 60.0},
            "initial_state": str(rng.choice(["rest_undeformed", "steady_spin"])),
            "output": {"dt_s": float(rng.choice([0.5, 1.0, 2.5]))},
        })


@pytest.mark.parametrize("index,scenario", list(enumerate(random_scenarios(6))))
def test_fast_path_matches_reference_on_random_scenarios(index, scenario):
    for signal, (peak_error, max_error, peak) in deviations(scenario).items():
        assert peak_error <= 1e-4 * peak + 1e-15, (index, signal, peak_error, peak)



def test_the_reference_path_hands_its_solver_options_to_scipy():
    from wispsim.inputs import ScenarioInputs
    from wispsim.models.chain import Prepared, reference

    sc = wispsim.Scenario.from_dict({"deployment": {"operation": "fixed", "initial_length_m": 15.0, "hold_s": 5.0}})
    prep = Prepared(ScenarioInputs(sc))
    with pytest.raises(ValueError, match="^`method` must be one of"):
        reference(prep, method="no such method")
    with pytest.raises(ValueError, match="^method must be 'fast' or 'reference', not 'dop853'$"):
        wispsim.simulate(sc, method="dop853")


def test_a_failed_reference_integration_names_its_stage_its_segment_and_scipys_reason():
    """A 20 s smooth extrusion 15 -> 22 m (one switch, n = 3 -> 4, at 12.2 s) whose inputs turn NaN
    after 5 s: scipy gives up in the first stage."""
    from wispsim.inputs import ScenarioInputs
    from wispsim.integrate import DivergenceError
    from wispsim.models.chain import Prepared, reference

    prep = Prepared(ScenarioInputs(wispsim.Scenario.from_dict({
        "spin": {"kind": "spinup", "omega_rad_s": [0.02, 0.0, 0.01], "rise_time_s": 30.0},
        "deployment": {"operation": "extrude", "initial_length_m": 15.0, "final_length_m": 22.0, "profile": "smooth",
                       "duration_s": 20.0, "hold_s": 0.0}})))
    clean = prep.inputs

    def poisoned(t, n):
        omega, omega_dot, d, d_dot, d_ddot = clean(t, n)
        return omega, omega_dot, np.where(t > 5.0, np.nan, d), d_dot, d_ddot

    prep.inputs = poisoned
    message = (f"reference integration failed in stage n = 3 (0..{prep.plan.switch_times[0]:.6g} s): "
               "Required step size is less than spacing between numbers.")
    with pytest.raises(DivergenceError, match="^" + re.escape(message) + "$"):
        reference(prep)


def test_stream_and_batch_equal_simulate():
    sc = wispsim.preset("fig2")
    full = wispsim.simulate(sc)
    parts = [part for _, part in wispsim.simulate_stream(sc, chunk_points=250)]
    joined = wispsim.concat_results(parts)
    assert len(parts) > 3
    assert np.array_equal(joined.t, full.t)
    assert np.allclose(joined.root_moment, full.root_moment, rtol=0, atol=1e-12 * full.root_moment.max())
    batch = wispsim.simulate_batch([sc, {"chain": {"modes": 5}}])
    assert np.array_equal(batch[0].tip_y, full.tip_y)
    assert isinstance(batch[1], wispsim.ScenarioError)


def test_non_finite_state_stops_with_time_and_stage():
    """Guard rail: a run producing non-finite numbers names the time and stage."""
    from wispsim.integrate import DivergenceError
    from wispsim.inputs import ScenarioInputs
    from wispsim.models.chain import Prepared, fast_windows

    prep = Prepared(ScenarioInputs(wispsim.preset("fig1")))
    clean = prep.inputs

    def poisoned(t, n):
        omega, omega_dot, d, d_dot, d_ddot = clean(t, n)
        return omega, omega_dot, np.where(t > 500.0, np.nan, d), d_dot, d_ddot

    prep.inputs = poisoned
    with pytest.raises(DivergenceError, match=r"t = 50\d(\.\d+)? s \(stage n = \d+\)"):
        list(fast_windows([prep], None))



def test_a_divergence_names_the_step_where_it_happened_and_that_steps_stage():
    """The inputs poisoned from within one step on: the message names the end of that step and the
    stage the step belongs to (from the deployment plan: the stage before a switch at its end, the
    new one after it), for the first step (ending at the first switch), the step that ends at a
    switch and the step after it."""
    from wispsim.integrate import DivergenceError
    from wispsim.inputs import ScenarioInputs
    from wispsim.models.chain import Prepared, _step_plan, fast_windows

    sc = wispsim.preset("fig1").with_overrides({"deployment.initial_length_m": 4 * 5.0 - 0.01})
    prep = Prepared(ScenarioInputs(sc))
    clean, plan = prep.inputs, prep.plan
    nodes = _step_plan(prep)[0]
    switch = int(np.searchsorted(nodes, plan.switch_times[3]))
    assert nodes[switch] == plan.switch_times[3] and nodes[1] == plan.switch_times[0]
    for step in (0, switch - 1, switch):
        x = nodes[step] + 0.1 * (nodes[step + 1] - nodes[step])  # before both Gauss points of the step

        def poisoned(t, n, x=x):
            omega, omega_dot, d, d_dot, d_ddot = clean(t, n)
            return omega, omega_dot, np.where(t > x, np.nan, d), d_dot, d_ddot

        prep.inputs = poisoned
        stage = plan.n_initial + int(np.sum(plan.switch_times <= x))
        message = f"non-finite state at t = {nodes[step + 1]:.6g} s (stage n = {stage})"
        with pytest.raises(DivergenceError, match="^" + re.escape(message) + "$"):
            list(fast_windows([prep], 8))


def test_the_fast_paths_interpolated_step_propagators_are_each_steps_own():
    """Along its smooth pieces the fast path interpolates the step propagators from steps that start
    between two of the run's steps: with 0.5 s steps (the output grid) and pieces long enough to be
    interpolated, across a spin-up's end and the input breakpoints of an extrusion, each distinct
    step's propagator is its own Magnus-4 exponential, computed at the step's Gauss points."""
    from wispsim.inputs import ScenarioInputs
    from wispsim.integrate import GAUSS, augmented_matrices, exponentials, magnus_exponents
    from wispsim.models.chain import Prepared, _step_propagators

    sc = wispsim.Scenario.from_dict({
        "chain": {"link_length_m": 5.0, "modes": 4},
        "spin": {"kind": "spinup", "omega_rad_s": [0.02, 0.01, 0.03], "rise_time_s": 200.0},
        "deployment": {"operation": "extrude", "initial_length_m": 15.0, "final_length_m": 30.0, "profile": "smooth",
                       "duration_s": 300.0, "hold_s": 0.0},
        "output": {"dt_s": 0.5}})
    prep = Prepared(ScenarioInputs(sc))
    grid = prep.steps()
    nodes, stage, run = grid.nodes, grid.stage, grid.run
    propagators = _step_propagators([prep], grid)
    assert len(propagators.starts) > 5  # pieces interpolated: the check is not trivial
    first = np.flatnonzero(np.diff(run, prepend=-1))
    t0, h, n = nodes[first], np.diff(nodes)[first], np.tile(stage[first], 2)
    A = augmented_matrices(prep.moving, n, prep.inputs(np.concatenate([t0 + GAUSS[0] * h, t0 + GAUSS[1] * h]), n),
                           prep.moving_zeta)
    own = exponentials(magnus_exponents(A[: len(h)], A[len(h) :], h))
    off = np.abs(propagators(0, len(first))[:, 0] - own) / np.abs(own).max(axis=0).clip(1e-300)
    # measured 2.0e-13 of each entry's largest size (pieces of 0.15 of the coefficients' timescale;
    # 5.0e-15 with 0.1); nodes placed 0.1 % of a piece off give 2.8e-4
    assert off.max() < 5e-13, off.max()


def test_fast_path_with_many_modes_matches_reference():
    """12 modes on a 15 m boom (fastest mode 465 rad/s): the step follows the fastest kept mode."""
    sc = wispsim.Scenario.from_dict({
        "chain": {"link_length_m": 2.5, "modes": 12},
        "deployment": {"operation": "extrude", "initial_length_m": 15, "final_length_m": 20, "profile": "smooth",
                       "duration_s": 100, "hold_s": 10}})
    for signal, (peak_error, max_error, peak) in deviations(sc).items():
        assert max_error <= 1e-4 * peak + 1e-15, (signal, max_error, peak)
