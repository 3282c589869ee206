"""A sweep row's own work outside the solver, checked against the plain way of doing it.

A row's scenario is checked field by field only where it changes the (already valid) base; here
every outcome, a scenario or the validator's errors, equals validating the whole merged scenario
with ``Scenario.from_dict``. A chain's link rotation equals its definition evaluated link by link,
its peak from the times that can hold it equals the peak of the whole series, and the table equals
the records converted by pandas column by column.
"""

from __future__ import annotations

import copy
import importlib
import math

import numpy as np
import pytest

import wispsim
from wispsim.result import Result, link_rotations, peak_link_rotation
from wispsim.scenario import Scenario, ScenarioError

sw = importlib.import_module("wispsim.sweep")
DEG = math.pi / 180


def merged_then_validated(base: Scenario, overrides: dict):
    """The whole merged scenario through the one validator: the Scenario, or its (field, message) list."""
    raw = copy.deepcopy(base.data)
    for dotted, value in overrides.items():
        section, _, name = dotted.rpartition(".")
        (raw[section] if section else raw)[name] = copy.deepcopy(value)
    try:
        return Scenario.from_dict(raw)
    except ScenarioError as exc:
        return exc.errors


def outcome(fn):
    try:
        return fn()
    except ScenarioError as exc:
        return exc.errors


FIG1 = wispsim.preset("fig1")
TABLE = FIG1.with_overrides({"spin.kind": "table", "spin.table_t_s": [0.0, 100.0],
                             "spin.table_omega_rad_s": [[0.0, 0.0, 0.0], [DEG, 0.0, 0.0]]})
CASES = [
    (FIG1, {"deployment.duration_s": 900.0, "spin.omega_rad_s": [0.5 * DEG, 0.0, 0.1 * DEG]}),
    (FIG1, {"chain.modes": 6, "chain.damping_ratio": [0.01, 0.02, 0.03, 0.04, 0.05, 0.06]}),
    (FIG1, {"boom.EI_Nm2": 1e5, "boom.EJ_Nm2": None, "model": "continuum", "initial_state": "steady_spin"}),
    (FIG1, {"deployment.profile": "smooth", "deployment.duration_s": None, "output.dt_s": 2}),
    (TABLE, {"spin.table_omega_rad_s": [[0.0, 0.0, 0.0], [0.0, DEG, 0.0]]}),
    # rejected: one field, several fields (the validator's order, not the overrides'), cross-field rules
    (FIG1, {"deployment.duration_s": -5.0}),
    (FIG1, {"spin.rise_time_s": "soon", "boom.youngs_modulus_Pa": 0.0, "model": "quantum"}),
    (FIG1, {"chain.modes": 3, "chain.damping_ratio": [0.1, 0.2]}),
    (FIG1, {"chain.link_length_m": 20.0}),
    (FIG1, {"deployment.duration_s": 1600.0}),
    (FIG1, {"deployment.final_length_m": 10.0}),
    (FIG1, {"spin.omega_rad_s": [0.6, 0.0, 0.0]}),
    (FIG1, {"output.dt_s": 0.01, "deployment.hold_s": 5000.0}),
    (TABLE, {"spin.table_t_s": [0.0, 0.0]}),
    (FIG1, {"chain.modes": 2.0, "deployment.hold_s": 0}),  # integral float and int: normalised alike
]


@pytest.mark.parametrize("base, overrides", CASES)
def test_checking_only_the_changed_fields_is_validating_the_whole_scenario(base, overrides):
    plain = merged_then_validated(base, overrides)
    fast = outcome(lambda: base.with_overrides(overrides))
    assert fast == plain
    if isinstance(plain, Scenario):
        assert fast.to_json() == plain.to_json()  # same types too (int vs float)
        assert outcome(lambda: sw.build_scenario(base, overrides)) == plain
        assert outcome(lambda: sw.build_scenario(base.to_dict(), overrides)) == plain


def test_pseudo_fields_and_errors_on_a_scenario_base_equal_those_on_its_data():
    for ov in ({"spin.rate_deg_s": 2.0, "deployment.duration_s": 700.0}, {"spin.tilt": 0.6, "spin.rate_deg_s": 0.5},
               {"spin.rate_deg_s": 40.0}, {"spin.tilt": 1.5}, {"spin.kind": "table", "spin.rate_deg_s": 1.0},
               {"spin.omega_rad_s": [0.0, 0.0, 0.0], "spin.rate_deg_s": 1.0}):
        assert outcome(lambda: sw.build_scenario(FIG1, ov)) == outcome(lambda: sw.build_scenario(FIG1.to_dict(), ov))
    with pytest.raises(ScenarioError, match="known: name, description, model"):
        FIG1.with_overrides({"deployment.nope": 1})


def test_a_changed_scenario_shares_no_mutable_data_with_its_base():
    new_omega = [0.1 * DEG, 0.0, 0.0]
    s = TABLE.with_overrides({"spin.omega_rad_s": new_omega, "deployment.hold_s": 10.0})
    s.data["spin"]["table_omega_rad_s"][1][0] = 99.0
    s.data["spin"]["omega_rad_s"][0] = 99.0
    s.data["chain"]["modes"] = 99
    assert TABLE.spin["table_omega_rad_s"][1][0] == DEG and TABLE.chain["modes"] == 4
    assert new_omega[0] == 0.1 * DEG


def test_a_base_the_validator_rejects_gives_error_rows_naming_its_field():
    base = FIG1.to_dict()
    base["chain"]["modes"] = 5
    recs = sw.run_chunk(base, [(0, {"deployment.hold_s": 10.0}), (1, {"chain.modes": 2})])
    assert recs[0]["status"] == "error" and "chain.modes: value 5 must be even" in recs[0]["error"]
    assert recs[1]["status"] == "error" and "chain.modes" in recs[1]["error"]


def link_by_link(x, y, n, L):
    """Largest link angle to b3 at each time: the links P_k P_k+1 (k < n) and P_n P_n+1 (P_n+1 on the axis)."""
    out = []
    for xi, yi, ni in zip(x, y, n):
        links = [math.hypot(xi[k] - xi[k + 1], yi[k] - yi[k + 1]) for k in range(ni - 1)]
        links.append(math.hypot(xi[ni - 1], yi[ni - 1]))
        out.append(math.atan(max(links) / L))
    return np.array(out)


@pytest.mark.parametrize("order", ["C", "F"])
def test_link_rotation_is_the_largest_link_angle_link_by_link(order):
    rng = np.random.default_rng(7)
    T, n_max, L = 40, 6, 2.5
    n = rng.integers(1, n_max + 1, size=T)
    x, y = rng.normal(size=(T, n_max)), rng.normal(size=(T, n_max))
    for i, k in enumerate(n):
        x[i, k:] = y[i, k:] = np.nan  # beyond the current stage, as the models store them
    res = Result(scenario=FIG1, t=np.arange(T, dtype=float), length=np.zeros(T), n_links=n, d=np.zeros(T),
                 tip_x=x[:, 0], tip_y=y[:, 0], root_moment_1=np.zeros(T), root_moment_2=np.zeros(T),
                 q=np.zeros((T, 0)), qdot=np.zeros((T, 0)), x_particles=np.asarray(x, order=order),
                 y_particles=np.asarray(y, order=order), omega=np.zeros((T, 3)), switch_times=np.zeros(0),
                 deployment_duration=0.0, link_length=L, exit_offset=0.0)
    np.testing.assert_allclose(res.link_rotation, link_by_link(x, y, n, L), rtol=1e-15, atol=0)


def test_the_peak_link_rotation_from_candidate_times_is_the_peak_of_the_whole_series():
    """Same float and the first time it occurs, also on ties, 1-ulp near ties, no deflection, a
    non-finite value and angles near 90 degrees (where the whole series is computed)."""
    rng = np.random.default_rng(1)
    for trial in range(600):
        T, m = int(rng.integers(1, 30)), int(rng.integers(1, 8))
        L = float(rng.choice([0.5, 5.0]))
        x, y = (rng.normal(size=(T, m)) * 10.0 ** rng.uniform(-12, 2) for _ in range(2))
        kind = trial % 6
        if kind == 1:
            x[:], y[:] = 0.0, 0.0
        elif kind == 2:  # the same largest link at several times
            x[:], y[:] = np.round(x, 1), np.round(y, 1)
            x[rng.integers(0, T)], y[rng.integers(0, T)] = x[0], y[0]
        elif kind == 3:
            x *= 1e6
        elif kind == 4:
            x[rng.integers(0, T), rng.integers(0, m)] = rng.choice([np.inf, -np.inf, np.nan])
        elif kind == 5:
            y[:] = 0.0
            x[:] = np.nextafter(1.0, rng.choice([0.0, 2.0], size=x.shape))
        n = rng.integers(1, m + 1, size=T)
        for i, k in enumerate(n):
            x[i, k:] = y[i, k:] = np.nan
        with np.errstate(invalid="ignore"):
            series = link_rotations(x, y, n, L)
            got = peak_link_rotation(x, y, n, L)
        i = int(np.argmax(series))
        assert got[1] == i and (got[0] == series[i] or np.isnan(got[0]) and np.isnan(series[i])), (trial, got, i)
    # two one-link times whose x^2 + y^2 order is the opposite of their angles' order: the peak is at t1
    x, y = np.array([[0.37707950078850067], [0.9701907573385761]]), np.array([[1.110376186609393], [0.6586760357557597]])
    series = link_rotations(x, y, [1, 1], 1.0)
    assert x[0, 0] ** 2 + y[0, 0] ** 2 > x[1, 0] ** 2 + y[1, 0] ** 2 and series[0] < series[1]
    assert peak_link_rotation(x, y, [1, 1], 1.0) == (float(series[1]), 1)


def test_a_chain_summary_reads_the_peak_rotation_of_its_series():
    res = wispsim.simulate(FIG1.with_overrides({"deployment.hold_s": 60.0}))
    s = res.summary
    i = int(np.argmax(res.link_rotation))
    assert s["peak_link_rotation_rad"] == res.link_rotation[i] and s["peak_link_rotation_time_s"] == res.t[i]
    assert res.link_rotation.max() > 1e-3


def test_the_table_is_the_records_converted_column_by_column_by_pandas():
    import pandas as pd

    from wispsim.sweep.spec import column_types
    from wispsim.sweep.table import frame

    spec = sw.parse_spec({"base": "fig1", "set": {"deployment.hold_s": 30.0},
                          "axes": [{"field": "deployment.duration_s", "values": [700.0, 1700.0]},
                                   {"field": "model", "values": ["linear", "continuum"]},
                                   {"field": "deployment.paper_offset_s", "values": [None, 10.0]}]})
    records = sw.run_chunk(spec.base, [(r, spec.overrides(r)) for r in range(spec.n_rows)])
    for rec in records:
        rec.update(spec.axis_columns(rec["row"]), spec_hash=spec.hash)
    assert {r["status"] for r in records} == {"ok", "error"}  # 1700 s is longer than the paper profile
    types = column_types(spec)
    for subset in (records[::-1], records[:1], []):
        plain = pd.DataFrame(sorted(subset, key=lambda r: r["row"]), columns=spec.columns)
        for c in spec.columns:
            plain[c] = plain[c].astype({"int": "int64", "float": "float64", "bool": "boolean"}.get(types[c], object))
        plain.index = pd.Index(plain["row"].to_numpy(), dtype="int64") if subset else pd.RangeIndex(0)
        pd.testing.assert_frame_equal(frame(spec, subset), plain, check_exact=True)
