"""The one validator, JSON round trips, the CLI, bad input."""

import csv
import io
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import wispsim
from wispsim import Scenario, ScenarioError
from wispsim.cli import main


def errors_of(raw):
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(raw)
    return info.value


@pytest.mark.parametrize("raw,field,words", [
    ({"deployment": {"initial_length_m": -15}}, "deployment.initial_length_m", "out of range"),
    ({"deployment": {"v_max_m_s": float("nan")}}, "deployment.v_max_m_s", "not finite"),
    ({"chain": {"modes": 8}}, "chain.modes", "shortest stage"),
    ({"chain": {"modes": 3}}, "chain.modes", "even"),
    ({"chain": {"modes": 4, "damping_ratio": [0.05, 0.05]}}, "chain.damping_ratio", "need one value"),
    ({"deployment": {"v_max_m_s": 0.05}}, "deployment.v_max_m_s", "never reaching"),
    ({"chain": {"link_length_m": 20}}, "chain.link_length_m", "longer than the shortest"),
    ({"chain": {"link_length_m": 0.1}}, "chain.link_length_m", "at most 600"),
    ({"deployment": {"operation": "extrude", "final_length_m": 10}}, "deployment.final_length_m", "greater"),
    ({"deployment": {"operation": "sideways"}}, "deployment.operation", "not one of"),
    ({"deployment": {"duration_s": 5000}}, "deployment.duration_s", "longer than the paper profile"),
    ({"spin": {"omega_rad_s": [1, 0]}}, "spin.omega_rad_s", "list of 3"),
    ({"spin": {"omega_rad_s": [0, 0, "fast"]}}, "spin.omega_rad_s[2]", "not a number"),
    ({"spin": {"kind": "table", "table_t_s": [0, 0], "table_omega_rad_s": [[0, 0, 0], [0, 0, 0]]}},
     "spin.table_t_s[1]", "not greater"),
    ({"deployment": {"hold_s": 99900}}, "deployment.hold_s", "cap"),
    ({"output": {"dt_s": 0.005}}, "output.dt_s", "output points"),
    ({"boom": {"tube_wall_m": 0.04}}, "boom.tube_wall_m", "less than half"),
    ({"colour": "red"}, "colour", "unknown field"),
    ({"chain": {"modez": 4}}, "chain.modez", "unknown field"),
    ({"chain": {"modes": True}}, "chain.modes", "not an integer"),
])
def test_bad_input_names_the_field(raw, field, words):
    err = errors_of(raw)
    assert err.field == field
    assert words in str(err)


def test_upload_that_is_not_a_scenario():
    for text in (b"\x89PNG\r\n", "[1, 2, 3]", "{not json", '{"chain": {"modes": NaN}}', "null"):
        with pytest.raises(ScenarioError) as info:
            Scenario.from_json(text)
        assert info.value.field in ("(file)", "(scenario)", "chain.modes")


def test_json_round_trip_and_overrides():
    s = wispsim.preset("fig6")
    again = Scenario.from_json(s.to_json())
    assert again == s and again.to_json() == s.to_json()
    t = s.with_overrides({"deployment.v_max_m_s": 0.2, "chain.modes": 2})
    assert t.get("deployment.v_max_m_s") == 0.2 and s.get("deployment.v_max_m_s") == 0.133
    with pytest.raises(ScenarioError):
        s.with_overrides({"deployment.nope": 1})


def test_paper_timing_is_1387_s():
    """docs/model.md: v_max 0.133, T_max 1500 covers 134.6 m in 1387 s; both presets take ~1390 s for 135 m."""
    from wispsim.deployment import _paper_distance, plan

    assert _paper_distance(1387.0, 0.133, 1500.0, 0.0, True) == pytest.approx(134.6, abs=0.05)
    for name in ("fig1", "fig2"):
        p = plan(wispsim.preset(name).deployment, 5.0)
        assert p.t_end == pytest.approx(1390, abs=3)
        assert p.distance(p.t_end) == pytest.approx(135.0, rel=1e-9)
    ext = plan(wispsim.preset("fig1").deployment, 5.0)
    _, v0, _ = ext.kinematics(np.array([0.0, ext.t_end - 1e-6]))
    assert v0[0] == pytest.approx(0.133, rel=1e-3) and v0[1] == pytest.approx(0.0, abs=1e-6)  # time reverse
    printed = Scenario.from_dict({"deployment": {"paper_offset_s": 0.0}})
    assert plan(printed.deployment, 5.0).t_end == pytest.approx(1140, abs=10)  # Eq. 34 from t = 0


def test_smooth_profile_starts_and_stops_at_rest():
    sc = Scenario.from_dict({"deployment": {"profile": "smooth", "duration_s": 1200.0}})
    from wispsim.deployment import plan

    p = plan(sc.deployment, 5.0)
    length, speed, accel = p.kinematics(np.array([0.0, 600.0, 1200.0 - 1e-9]))
    assert speed[0] == 0 and abs(speed[2]) < 1e-9 and abs(accel[0]) < 1e-12 and abs(accel[2]) < 1e-6
    assert p.distance(1200.0) == pytest.approx(135.0)


def test_cli_run_writes_csv_and_summary(tmp_path):
    out, summary = tmp_path / "r.csv", tmp_path / "s.json"
    assert main(["run", "fig1", "--out", str(out), "--summary", str(summary), "--set", "deployment.hold_s=100"]) == 0
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0]) == ["t_s", "length_m", "n_links", "tip_x_m", "tip_y_m", "root_moment_Nm"]
    s = json.loads(summary.read_text())
    for key in ("peak_tip_x_m", "peak_tip_y_m", "peak_root_moment_Nm", "root_moment_ratio", "deployment_duration_s",
                "peak_tip_y_time_s", "peak_root_moment_time_s"):
        assert key in s
    assert float(rows[-1]["t_s"]) == pytest.approx(s["deployment_duration_s"] + 100)
    assert max(float(r["root_moment_Nm"]) for r in rows) == pytest.approx(s["peak_root_moment_Nm"], rel=1e-15)


def test_cli_run_writes_csv_to_standard_output_for_a_dash(tmp_path, capsys, monkeypatch):
    """--out -: the CSV alone on standard output (pipes take it as it is), the summary line on
    standard error; no file named '-'."""
    monkeypatch.chdir(tmp_path)
    assert main(["run", "fig1", "--out", "-", "--set", "deployment.hold_s=100"]) == 0
    captured = capsys.readouterr()
    assert captured.out == wispsim.simulate(wispsim.preset("fig1").with_overrides({"deployment.hold_s": 100})).to_csv()
    assert captured.err.startswith("fig1") and "rows -> standard output" in captured.err
    assert not (tmp_path / "-").exists()


def test_cli_user_errors_exit_2_without_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"chain": {"modes": 99}}')
    assert main(["run", str(bad), "--out", str(tmp_path / "x.csv")]) == 2
    assert main(["run", "fig1", "--out", str(tmp_path / "x.csv"), "--set", "deployment.v_max_m_s=-1"]) == 2
    assert main(["run", "nosuch", "--out", str(tmp_path / "x.csv")]) == 2
    assert main(["modes", "fig1", "--length", "-3"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "chain.modes" in err and "deployment.v_max_m_s" in err


def test_cli_scenario_round_trips_to_identical_results(tmp_path, capsys):
    assert main(["scenario", "fig5"]) == 0
    exported = tmp_path / "fig5.json"
    exported.write_text(capsys.readouterr().out)
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    main(["run", "fig5", "--out", str(a)])
    main(["run", str(exported), "--out", str(b)])
    assert a.read_text() == b.read_text()
    values = np.loadtxt(io.StringIO(a.read_text()), delimiter=",", skiprows=1)
    assert np.array_equal(values[:, 4], wispsim.simulate(wispsim.preset("fig5")).tip_y)  # CSV is exact


def test_cli_modes_prints_spinning_frequencies(capsys):
    assert main(["modes", "fig1", "--length", "150"]) == 0
    out = capsys.readouterr().out
    assert "n = 29" in out and "rad/s" in out and "Hz" in out


# --- property-based: the scenario space ----------------------------------------------------
lengths = st.floats(10.0, 60.0)


@st.composite
def scenarios(draw):
    op = draw(st.sampled_from(["extrude", "retract", "fixed"]))
    a, b = sorted([draw(lengths), draw(lengths)])
    if b - a < 1.0:
        b = a + 1.0
    L = draw(st.floats(1.0, 5.0))
    raw = {
        "chain": {"link_length_m": L, "modes": draw(st.sampled_from([2, 4])), "damping_ratio": draw(st.floats(0, 0.3)),
                  "exit_offset_m": draw(st.floats(0, 3))},
        "spin": {"kind": draw(st.sampled_from(["constant", "spinup"])),
                 "omega_rad_s": [draw(st.floats(-0.05, 0.05)) for _ in range(3)], "rise_time_s": draw(st.floats(1, 200))},
        "deployment": {"operation": op, "initial_length_m": a if op == "extrude" else b,
                       "final_length_m": b if op == "extrude" else a, "profile": draw(st.sampled_from(["paper", "smooth"])),
                       "duration_s": draw(st.floats(50, 400)), "hold_s": draw(st.floats(0, 100))},
        "initial_state": draw(st.sampled_from(["rest_undeformed", "steady_spin"])),
        "output": {"dt_s": draw(st.floats(0.5, 5))},
    }
    if draw(st.booleans()):
        raw["deployment"]["duration_s"] = None
        raw["deployment"]["v_max_m_s"] = draw(st.floats(0.01, 1.0))
    return raw


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_valid_scenarios_never_crash_and_invalid_ones_raise_the_validators_error(raw):
    try:
        sc = Scenario.from_dict(raw)
    except ScenarioError as exc:
        assert exc.errors and all(isinstance(f, str) and m for f, m in exc.errors)
        return
    r = wispsim.simulate(sc)
    for name in ("tip_x", "tip_y", "root_moment", "length"):
        assert np.all(np.isfinite(getattr(r, name))), name
    assert math.isfinite(r.summary["peak_root_moment_Nm"])


def test_a_scenario_error_crosses_processes_as_itself():
    import pickle

    err = ScenarioError([("spin.omega_rad_s", "value 9 is out of range"), ("output.dt_s", "must be > 0")])
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is ScenarioError and back.errors == err.errors and str(back) == str(err)
    assert back.field == "spin.omega_rad_s"
