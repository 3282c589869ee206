"""Runs computed together (``wispsim.simulate_batch``: scenarios that differ only in the spin share
one batch of the fast path) against the same runs one by one."""

import numpy as np
import pytest

import wispsim
from wispsim.integrate import exponentials, propagate
from wispsim.propagators import SmoothPropagators

SIGNALS = ("tip_x", "tip_y", "root_moment_1", "root_moment_2", "x_particles", "y_particles", "q", "qdot")


def _spins():
    """Spins of one step grid (one kind, the same rise time): different rates and axes, all three
    components moving, so that every coordinate of both planes is active."""
    return [{"kind": "spinup", "omega_rad_s": w, "rise_time_s": 150.0}
            for w in ([0.02, 0.01, 0.005], [0.005, 0.03, 0.01], [0.01, 0.01, 0.02], [0.03, 0.002, 0.001])]


def _scenarios(model, initial_state="rest_undeformed"):
    base = {"model": model, "initial_state": initial_state, "chain": {"link_length_m": 5.0, "modes": 4},
            "deployment": {"operation": "extrude", "initial_length_m": 15.0, "final_length_m": 40.0,
                           "profile": "smooth", "duration_s": 300.0, "hold_s": 60.0}}
    return [wispsim.Scenario.from_dict({**base, "spin": spin}) for spin in _spins()]


def _assert_same(batched, alone, rtol):
    assert batched.model == alone.model and np.array_equal(batched.t, alone.t)
    for name in SIGNALS:
        a, b = getattr(batched, name), getattr(alone, name)
        scale = np.nanmax(np.abs(b))
        assert scale > 0, name  # the signal moves: the comparison is not of zeros
        assert np.allclose(a, b, rtol=0, atol=rtol * scale, equal_nan=True), (name, np.nanmax(np.abs(a - b)) / scale)
    assert batched.summary["peak_root_moment_Nm"] == pytest.approx(alone.summary["peak_root_moment_Nm"], rel=rtol)


@pytest.mark.parametrize("model", ["linear", "continuum"])
@pytest.mark.parametrize("initial_state", ["rest_undeformed", "steady_spin"])
def test_a_batch_gives_each_scenario_its_own_run(model, initial_state):
    scenarios = _scenarios(model, initial_state)
    batched = wispsim.simulate_batch(scenarios)
    for b, sc in zip(batched, scenarios):
        # measured 8.4e-14 of each signal's peak (the beam's M1; the chain's 0): BLAS rounds a
        # row's product differently with its place among the batch's rows
        _assert_same(b, wispsim.simulate(sc), 3e-13)
    if model == "linear":  # the chain's results carry the beam's peaks, as simulate's do
        assert all("discretization_error" in b.summary for b in batched)


def test_a_batch_of_two_chain_runs_gives_each_its_own_run():
    """The smallest batch: the chain's particle deflections take a single run's rows in place and a
    batch's rows in one product, so two runs are the first case of the second."""
    scenarios = _scenarios("linear")[:2]
    for b, sc in zip(wispsim.simulate_batch(scenarios), scenarios):
        _assert_same(b, wispsim.simulate(sc), 3e-13)

def test_a_batch_runs_together_only_what_shares_a_step_grid():
    from wispsim.inputs import ScenarioInputs
    from wispsim.models import beam

    a, b, c, d = (beam.Prepared(ScenarioInputs(s)) for s in _scenarios("continuum"))
    assert a.batch_key() == b.batch_key() == c.batch_key() == d.batch_key()
    sc = _scenarios("continuum")[0]
    for change in ({"deployment.duration_s": 301.0}, {"chain.damping_ratio": 0.02}, {"spin.rise_time_s": 100.0},
                   {"spin.omega_rad_s": [0.02, 0.0, 0.0]}, {"chain.modes": 6}, {"chain.exit_offset_m": 1.0}):
        assert beam.Prepared(ScenarioInputs(sc.with_overrides(change))).batch_key() != a.batch_key(), change


def test_a_mixed_batch_keeps_its_order_errors_and_models():
    scs = _scenarios("continuum")[:2] + [{"chain": {"modes": 5}}] + _scenarios("linear")[:1] + \
        [wispsim.preset("fig1").with_overrides({"model": "nonlinear", "deployment.hold_s": 0.0,
                                                "deployment.final_length_m": 20.0})]
    out = wispsim.simulate_batch(scs)
    assert isinstance(out[2], wispsim.ScenarioError) and "chain.modes" in str(out[2])
    assert [r.model for i, r in enumerate(out) if i != 2] == ["continuum", "continuum", "linear", "nonlinear"]
    for i in (0, 1, 3):
        _assert_same(out[i], wispsim.simulate(scs[i]), 3e-13)
    assert np.array_equal(out[4].root_moment, wispsim.simulate(scs[4]).root_moment)  # run alone


def test_a_failing_batch_runs_again_one_by_one(monkeypatch):
    from wispsim.integrate import DivergenceError
    from wispsim.models import beam

    batch = beam.simulate_batch
    scenarios = _scenarios("continuum")
    bad = scenarios[2]

    def one_diverges(preps):  # as a batch with the third scenario in it does
        if any(p.scenario is bad for p in preps):
            raise DivergenceError("non-finite state")
        return batch(preps)

    monkeypatch.setattr(beam, "simulate_batch", one_diverges)
    out = wispsim.simulate_batch(scenarios)
    assert isinstance(out[2], DivergenceError)
    for i in (0, 1, 3):
        _assert_same(out[i], wispsim.simulate(scenarios[i]), 0.0)  # each alone: the same arithmetic


def _oscillators(kinked):
    """Magnus-type exponents of x'' = -w_m(t)^2 x + f(t) of several runs m, steps of 1 s; the runs
    in ``kinked`` have a frequency whose slope jumps inside a piece (its checks must fail), the
    others are smooth; with a record of (member, position) asked for."""
    asked = []

    def frequency(t, m):
        return np.where(np.isin(m, kinked), 1.5 + 0.002 * np.abs(t - 300.2), 1.0 + 0.5 * np.cos(t / 200 + m))

    def exponents(position, member):
        asked.extend(zip(np.asarray(member).tolist(), np.asarray(position).tolist()))
        t = np.asarray(position, float) + 0.5
        X = np.zeros((len(t), 3, 3))
        X[:, 0, 1] = 1.0
        X[:, 1, 0] = -frequency(t, member) ** 2
        X[:, 1, 2] = 0.1 + 0.01 * member
        return X

    return exponents, asked


def test_a_piece_whose_check_fails_is_halved_for_that_run_alone():
    n = 600
    exponents, asked = _oscillators(kinked=[1])
    t0, h, cut, timescale = np.arange(n, dtype=float), np.ones(n), np.zeros(n, bool), np.full(n, 1e4)
    together = SmoothPropagators(exponents, t0, h, cut, timescale, members=3)
    E = together(0, n)
    asked_together = sorted(asked)
    for m in range(3):
        asked.clear()
        alone = SmoothPropagators(lambda p, _, m=m: exponents(p, np.full(len(p), m)), t0, h, cut, timescale)(0, n)[:, 0]
        assert sorted(p for k, p in asked_together if k == m) == sorted(p for _, p in asked)  # the same steps
        own = exponentials(exponents(np.arange(n, dtype=float), np.full(n, m)))
        assert np.abs(alone - own).max() < 1e-11 * np.abs(own).max()
        assert np.abs(E[:, m] - alone).max() <= 1e-15 * np.abs(own).max()
    # the kinked run asked for more steps than the smooth ones: its pieces alone were halved
    count = [sum(1 for k, _ in asked_together if k == m) for m in range(3)]
    assert count[1] > count[0] == count[2]


def test_propagation_of_several_runs_is_each_runs_product():
    rng = np.random.default_rng(3)
    E = np.eye(5) + 0.1 * rng.normal(size=(77, 3, 5, 5))  # steps, runs: not a multiple of the block
    s0 = rng.normal(size=(3, 5))
    states = propagate(E, s0)
    assert states.shape == (78, 3, 5)
    for m in range(3):
        s = [s0[m]]
        for Ei in E[:, m]:
            s.append(Ei @ s[-1])
        assert np.allclose(states[:, m], s, rtol=1e-12, atol=1e-12 * np.abs(s).max())
        assert np.array_equal(states[:, m], propagate(E[:, m], s0[m]))


@pytest.mark.parametrize("model", ["linear", "continuum"])
def test_a_sweeps_rows_of_one_deployment_run_as_batches_and_equal_simulate(model, monkeypatch):
    import importlib

    from wispsim.models import beam, chain

    sw = importlib.import_module("wispsim.sweep")
    module = chain if model == "linear" else beam
    sizes = []
    batch = module.simulate_batch
    monkeypatch.setattr(module, "simulate_batch", lambda preps: sizes.append(len(preps)) or batch(preps))
    spec = {"base": "fig1", "set": {"deployment.hold_s": 60.0, "model": model},
            "axes": [{"field": "deployment.duration_s", "values": [700.0, 1300.0]},
                     {"field": "spin.rate_deg_s", "range": [0.25, 2.0], "count": 3}]}
    df = sw.sweep(spec, workers=0, chunk_size=6)
    assert sorted(sizes) == [3, 3]  # a batch per deployment
    parsed = sw.parse_spec(spec)
    for row in range(parsed.n_rows):
        one = wispsim.simulate(parsed.scenario(row)).summary
        for c in ("peak_tip_x_m", "peak_tip_y_m", "peak_root_moment_Nm", "root_moment_ratio", "peak_link_rotation_rad"):
            assert df.loc[row, c] == pytest.approx(one[c], rel=1e-12, abs=0), (row, c)
        assert df.loc[row, "linear_valid"] == one["linear_valid"]


@pytest.mark.parametrize("model", ["linear", "continuum"])
def test_a_batch_of_spin_tables_gives_each_its_own_run(model):
    """Tables of the same times (one step grid) with other rates: each run's table is its own (the
    ramp that constant spins and spin-ups share does not apply)."""
    base = _scenarios(model)[0].to_dict()
    times = [0.0, 100.0, 250.0, 400.0]
    tables = ([[0.0, 0.0, 0.0], [0.01, 0.005, 0.002], [0.02, 0.0, 0.004], [0.02, 0.0, 0.004]],
              [[0.0, 0.0, 0.0], [0.002, 0.02, 0.001], [0.004, 0.03, 0.0], [0.01, 0.03, 0.002]],
              [[0.0, 0.0, 0.0], [0.01, 0.01, 0.01], [0.005, 0.02, 0.015], [0.0, 0.02, 0.01]])
    scenarios = [wispsim.Scenario.from_dict({**base, "spin": {"kind": "table", "table_t_s": times,
                                                               "table_omega_rad_s": w}}) for w in tables]
    for b, sc in zip(wispsim.simulate_batch(scenarios), scenarios):
        _assert_same(b, wispsim.simulate(sc), 3e-13)


def test_batches_are_of_even_sizes_within_the_memory_bound(monkeypatch):
    import importlib
    import math

    from wispsim.models import beam

    simulate_module = importlib.import_module("wispsim.simulate")
    sizes = []
    batch = beam.simulate_batch
    monkeypatch.setattr(beam, "simulate_batch", lambda preps: sizes.append(len(preps)) or batch(preps))
    fig1 = wispsim.preset("fig1").with_overrides({"model": "continuum", "deployment.hold_s": 0.0})
    rates = [fig1.with_overrides({"spin.omega_rad_s": [math.radians(0.2 * (k + 1)), 0.0, 0.0]}) for k in range(10)]
    wispsim.simulate_batch(rates)
    assert sizes == [5, 5]  # BATCH_RUNS = 8: two batches, not 8 + 2
    sizes.clear()
    # one run's propagators alone: steps x n^2 floats (n = 5: one plane moves)
    from wispsim.inputs import ScenarioInputs

    one = len(beam.Prepared(ScenarioInputs(rates[0])).steps().nodes) * 25
    monkeypatch.setattr(simulate_module, "BATCH_FLOATS", 3 * one)
    wispsim.simulate_batch(rates)
    assert sorted(sizes) == [2, 2, 3, 3]  # at most 3 within the bound, evenly: 10 in four batches
