"""Unit tests of the dashboard's state (app/state.py), without a browser or panel (the library store: test_library.py)."""

from __future__ import annotations

import asyncio
import json
import math
import io
import pathlib
import sys

import numpy as np
import pytest

import wispsim

APP = pathlib.Path(__file__).resolve().parents[1] / "app"
sys.path.insert(0, str(APP))

import state as app_state  # noqa: E402
from state import AppState, field_to_param  # noqa: E402


@pytest.fixture
def st():
    s = AppState()
    s.run_sync()
    return s


def assert_same_csv(shown: str, expected: str):
    """The page's result arrives in windows (simulate_stream): the whole run's CSV to round-off."""
    head, expected_head = shown.splitlines()[0], expected.splitlines()[0]
    assert head == expected_head
    rows = [np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1) for text in (shown, expected)]
    np.testing.assert_allclose(rows[0], rows[1], rtol=1e-12, atol=1e-12)


def test_state_module_does_not_import_panel():
    import subprocess
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import state; "
            "print('panel' in sys.modules, 'bokeh' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(APP)], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_opens_with_fig1_computed_exactly(st):
    ref = wispsim.simulate(wispsim.preset("fig1"))
    assert st.scenario == wispsim.preset("fig1")  # untouched widgets: bit-exact preset
    assert_same_csv(st.csv_text(), ref.to_csv())
    assert st.result.summary["peak_root_moment_Nm"] == pytest.approx(ref.summary["peak_root_moment_Nm"], rel=1e-12)
    assert st.omega1_deg_s == pytest.approx(1.0)
    assert st.url_query() == {"preset": "fig1"}


def test_widget_units_are_converted_at_the_edge(st):
    peak0 = st.result.summary["peak_root_moment_Nm"]
    st.omega1_deg_s = 2.0  # watchers run the solve (no loop: param drives it to completion)
    assert st.scenario.get("spin.omega_rad_s")[0] == pytest.approx(2.0 * math.pi / 180.0, rel=1e-15)
    assert st.result.summary["peak_root_moment_Nm"] > 1.5 * peak0
    st.youngs_modulus_GPa = 150.0
    assert st.scenario.get("boom.youngs_modulus_Pa") == pytest.approx(150e9)
    # untouched fields keep the loaded value exactly
    assert st.scenario.get("deployment.v_max_m_s") == 0.133


def test_invalid_input_names_the_field_and_keeps_the_previous_result(st):
    good, gen = st.result, st.generation
    st.final_length_m = 5.0  # shorter than the initial length for an extrusion
    assert "final_length_m" in st.errors
    assert "deployment.final_length_m" in st.errors["final_length_m"]
    assert st.result is good and st.generation == gen
    assert st.message_kind == "danger"
    st.final_length_m = 150.0
    assert st.errors == {} and st.generation == gen + 1 and st.scenario == wispsim.preset("fig1")


def test_an_error_on_a_converted_field_gives_the_value_and_range_in_the_widgets_units(st):
    """ω₁ is typed in deg/s, E in GPa; the validator speaks rad/s and Pa. 0.5 rad/s is 28.647890 deg/s
    (180 / pi * 0.5), so the largest ω₁ a message may offer is 28.6478: 28.6479 is over the limit."""
    good = st.result
    st.omega1_deg_s = 40.0
    msg = st.errors["omega1_deg_s"]
    assert "spin.omega_rad_s[0]" in msg and "ω₁ = 40 deg/s (allowed >= -28.6478 and <= 28.6478 deg/s)" in msg
    assert "ω₁ = 40 deg/s" in st.message and st.result is good
    st.omega1_deg_s = 28.6479
    assert "omega1_deg_s" in st.errors and st.result is good
    st.omega1_deg_s = 28.6478  # the bound the message gave runs
    assert st.errors == {} and st.result is not good
    st.youngs_modulus_GPa = 0.0
    assert "Young's modulus E = 0 GPa (allowed > 1e-06 and <= 10000 GPa)" in st.errors["youngs_modulus_GPa"]
    st.youngs_modulus_GPa = 196.491
    st.v_max_m_s = -1.0  # a field in its scenario units: the validator's message as it is
    assert st.errors["v_max_m_s"] == "deployment.v_max_m_s: value -1.0 m/s is out of range (allowed > 0 and <= 100 m/s)"


def test_an_edited_preset_says_what_changed_instead_of_the_presets_description(st):
    """Fig. 1's description says "spin 1 deg/s" and "then 600 s of hold": under a run at 3 deg/s it
    was shown, downloaded and saved as the description of that run."""
    preset = wispsim.preset("fig1").data["description"]
    st.omega1_deg_s = 3.0
    st.hold_s = 100.0
    d = st.scenario.data
    assert d["name"] == "fig1-modified"
    assert d["description"] == f"fig1 with spin.omega_rad_s, deployment.hold_s changed. The preset: {preset}"
    assert json.loads(st.scenario_json())["description"] == d["description"]
    q = st.url_query()
    assert "description" not in json.loads(q["s"])  # the link stays short: made again when opened
    other = AppState()
    assert other.load_query(q, run=False) and other.current_scenario() == st.scenario
    st.omega1_deg_s, st.hold_s = 1.0, 600.0  # back to the preset: its own name and description
    assert st.scenario == wispsim.preset("fig1") and st.url_query() == {"preset": "fig1"}
    mine = wispsim.preset("fig1").with_overrides({"description": "my own words"})
    st.load_scenario(mine, preset="fig1", run=False)
    st.omega1_deg_s = 2.0
    assert st.scenario.data["description"] == "my own words"  # a description someone wrote is kept


def test_choosing_a_spin_table_with_none_loaded_says_where_a_table_comes_from(st):
    """The Spin choice offers "table (from a file)"; with no table loaded the message was the
    validator's alone ("need at least 2 rows"), which nothing on the page can act on."""
    good = st.result
    st.spin_kind = "table"
    msg = st.errors["spin_kind"]
    assert msg.startswith("spin.table_t_s: need at least 2 rows") and "upload (Files) a JSON" in msg
    assert st.result is good
    table = wispsim.preset("fig1").with_overrides({"spin.kind": "table", "spin.table_t_s": [0.0, 100.0],
                                                   "spin.table_omega_rad_s": [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]})
    st.load_scenario(table, run=False)
    st.run_sync()
    assert st.errors == {} and st.scenario == table
    st.spin_kind = "constant"
    st.spin_kind = "table"  # the file's table is still there: it runs
    assert st.errors == {} and st.scenario == table


def test_modes_error_goes_next_to_nu(st):
    st.modes = 16
    st.initial_length_m = 20.0  # n = 3 links at the shortest stage: nu <= 6
    assert "modes" in st.errors


def test_error_field_mapping():
    assert field_to_param("spin.omega_rad_s[2]") == "omega3_deg_s"
    assert field_to_param("deployment.duration_s") == "duration_s"
    assert field_to_param("chain.damping_ratio[3]") == "damping_ratio"
    assert field_to_param("spin.table_t_s") == "spin_kind"
    assert field_to_param("(file)") == "general"
    for f in app_state.UI_FIELDS:
        assert field_to_param(f.dotted if f.index is None else f"{f.dotted}[{f.index}]") == f.pname


def test_preset_fig2_switches_to_retraction(st):
    st.preset = "fig2"
    assert st.operation == "retract"
    r = st.result
    assert r.length[0] == pytest.approx(150.0) and r.length[-1] == pytest.approx(15.0)
    assert np.all(np.diff(r.length) <= 1e-12)
    assert st.scenario == wispsim.preset("fig2")


def test_all_presets_round_trip_through_the_widgets():
    s = AppState()
    s.run_sync()
    for name in list(wispsim.PRESETS)[::-1]:
        s.preset = name
        assert s.scenario == wispsim.preset(name), name
        assert s.current_scenario() == wispsim.preset(name)


def test_duration_fit_and_smooth_profile(st):
    st.fit_duration = True
    st.duration_s = 1200.0
    assert st.scenario.get("deployment.duration_s") == 1200.0
    assert st.result.summary["deployment_duration_s"] == pytest.approx(1200.0, rel=1e-6)
    st.fit_duration = False
    assert st.scenario.get("deployment.duration_s") is None
    st.profile = "smooth"
    assert st.scenario.get("deployment.duration_s") == st.duration_s


def test_spinup_and_fixed(st):
    st.preset = "fig4"
    assert st.spin_kind == "spinup" and st.operation == "fixed"
    assert st.scenario == wispsim.preset("fig4")
    st.rise_time_s = 100.0
    assert st.scenario.get("spin.rise_time_s") == 100.0


def test_url_round_trip(st):
    st.omega1_deg_s = 1.5
    st.hold_s = 300.0
    q = st.url_query()
    assert q["preset"] == "fig1" and len(q["s"]) < 200  # only the changed fields
    other = AppState()
    assert other.load_query(q, run=False)
    assert other.current_scenario() == st.scenario


@pytest.mark.parametrize("query", [
    {"preset": "fig9"},
    {"preset": "fig1", "s": "{not json"},
    {"preset": "fig1", "s": "[1, 2]"},
    {"preset": "fig1", "s": '{"spin": {"omega_rad_s": [3, 0, 0]}}'},
    {"preset": "fig1", "s": '{"spin": {"omega_rad_s": [NaN, 0, 0]}}'},
    {"preset": "fig1", "s": '{"spin": 5}'},
    {"preset": "fig1", "s": '{"evil": "__import__(\\"os\\")"}'},
    {"preset": "fig1", "s": "[" * 5000},
    {"preset": "fig1", "s": '{"a":' + "1" * 30000 + "}"},
])
def test_bad_url_gives_a_message_and_fig1(query):
    s = AppState()
    assert not s.load_query(query, run=True)
    assert s.message_kind == "warning" and "not loaded" in s.message
    assert s.scenario == wispsim.preset("fig1")
    s.omega1_deg_s = 2.0  # keeps working
    assert s.scenario.get("spin.omega_rad_s")[0] == pytest.approx(2 * math.pi / 180)


def test_upload_valid_file(st):
    scn = wispsim.preset("fig5").with_overrides({"name": "mine", "chain.damping_ratio": [0.05, 0.04, 0.03, 0.02]})
    assert st.load_upload(scn.to_json().encode(), "mine.json")
    assert st.preset == "custom" and st.scenario == scn  # the per-mode damping list is kept
    assert "ζ per mode" in st.damping_note
    assert_same_csv(st.csv_text(), wispsim.simulate(scn).to_csv())


@pytest.mark.parametrize("data", [
    b"{bad json", b"\xff\xfe\x00garbage", b"[]", b'{"deployment": {"v_max_m_s": "fast"}}',
    b'{"spin": {"omega_rad_s": [1e309, 0, 0]}}', b"x" * 1_000_001, b"", b'{"model": "nonlinear", "x": 1}',
])
def test_bad_upload_gives_a_message_and_the_app_keeps_working(st, data):
    good = st.result
    assert not st.load_upload(data, "bad.json")
    assert st.message_kind == "danger" and "bad.json" in st.message
    assert st.result is good
    st.omega2_deg_s = 0.5
    assert st.result is not good and st.scenario.get("spin.omega_rad_s")[1] == pytest.approx(0.5 * math.pi / 180)


def test_a_run_publishes_nothing_until_the_ui_is_ready():
    s = AppState()
    s.run_sync()
    before = s.result
    seen = []
    s.param.watch(lambda e: seen.append(e.name), ["running", "result", "generation"])

    async def main():
        ready = asyncio.Event()
        s.ready = ready.wait  # as while a part of the session's page is being built (main.py)
        task = asyncio.ensure_future(s.run())
        s.omega1_deg_s = 2.0  # also through request_run
        for _ in range(20):
            await asyncio.sleep(0.01)
        held = list(seen)
        ready.set()
        await task
        for _ in range(500):
            if not s.running and s.result is not before:
                break
            await asyncio.sleep(0.01)
        return held

    assert asyncio.run(main()) == []
    assert s.result is not before and s.scenario.get("spin.omega_rad_s")[0] == pytest.approx(2.0 * math.pi / 180)


def test_stale_runs_are_dropped():
    s = AppState()
    s.run_sync()
    published = []
    s.param.watch(lambda e: published.append(e.new.scenario.get("spin.omega_rad_s")[0]), "result")

    async def main():
        s.omega1_deg_s = 2.0  # schedules run A on this loop
        s.omega1_deg_s = 3.0  # schedules run B: A becomes stale
        for _ in range(500):
            await asyncio.sleep(0.01)
            if published and not s.running:
                break

    asyncio.run(main())
    assert published == [pytest.approx(3.0 * math.pi / 180)]
    assert s.scenario.get("spin.omega_rad_s")[0] == pytest.approx(3.0 * math.pi / 180)


def test_streamed_windows_concatenate_to_the_result():
    s = AppState()
    s.run_sync()
    chunks = []
    s.param.watch(lambda e: chunks.append(e.new), "chunk")
    started = []
    s.param.watch(lambda e: started.append(e.new), "started")

    async def main():
        app_state.STREAM_PUSH_INTERVAL_S, old = 0.0, app_state.STREAM_PUSH_INTERVAL_S
        try:
            s.dt_s = 0.5
            for _ in range(1000):
                await asyncio.sleep(0.01)
                if not s.running and s.result.scenario.get("output.dt_s") == 0.5:
                    break
        finally:
            app_state.STREAM_PUSH_INTERVAL_S = old

    asyncio.run(main())
    assert len(started) == 1 and len(chunks) > 1
    t = np.concatenate([c[1].t for c in chunks])
    np.testing.assert_array_equal(t, s.result.t)
    assert [c[2] for c in chunks] == sorted(c[2] for c in chunks) and chunks[-1][2] == 1.0


def test_pins_and_nonlinear_message(st):
    st.pin()
    st.omega1_deg_s = 2.0
    st.pin()
    assert [p["label"].split(":")[0] for p in st.pinned] == ["pin 1", "pin 2"]
    for _ in range(5):
        st.pin()
    assert len(st.pinned) == app_state.MAX_PINS
    st.clear_pins()
    assert st.pinned == []


def test_nonlinear_check_runs_in_a_worker_process_and_overlays():
    s = AppState()
    small = wispsim.Scenario.from_dict({"spin": {"omega_rad_s": [0.02, 0, 0]},
                                        "deployment": {"operation": "fixed", "initial_length_m": 30.0,
                                                       "hold_s": 30.0}})
    s.load_scenario(small, run=False)
    s.run_sync()
    asyncio.run(s.check_nonlinear())
    assert not s.nonlinear_running
    assert s.nonlinear_result is not None, s.nonlinear_message
    direct = wispsim.simulate(s.scenario.with_overrides({"model": "nonlinear"}))
    assert s.nonlinear_result.model == "nonlinear"
    np.testing.assert_array_equal(s.nonlinear_result.root_moment, direct.root_moment)
    assert s.nonlinear_message.startswith(f"nonlinear: peak M {direct.summary['peak_root_moment_Nm']:.4g} N·m")
    assert s.scenario.data["model"] == "linear"  # the shown run stays linear


def test_a_dead_nonlinear_worker_is_explained_and_replaced(monkeypatch):
    from concurrent.futures.process import BrokenProcessPool

    class DeadPool:
        def submit(self, *a, **k):
            raise BrokenProcessPool("worker killed")

    s = AppState()
    s.run_sync()
    monkeypatch.setattr(app_state, "_nonlinear_pool", DeadPool())
    asyncio.run(s.check_nonlinear())
    assert s.nonlinear_result is None and "worker process stopped" in s.nonlinear_message
    assert app_state._nonlinear_pool is None and not s.nonlinear_running


def test_failed_run_keeps_previous_result(st, monkeypatch):
    good = st.result

    def boom(scn, chunk_points=300):
        raise wispsim.SimulationError("diverged at t = 12 s in stage n = 3")
        yield  # pragma: no cover

    monkeypatch.setattr(app_state, "stream", boom)
    st.omega1_deg_s = 2.5
    assert st.result is good and "diverged" in st.message and not st.running


def test_sessions_are_independent():
    a, b = AppState(), AppState()
    a.run_sync()
    b.run_sync()
    a.omega1_deg_s = 2.0
    assert b.omega1_deg_s == pytest.approx(1.0) and b.scenario == wispsim.preset("fig1")


# ---- the continuous beam ----------------------------------------------------------------------------
def test_the_continuous_beam_is_a_model_choice_and_presets_stay_the_chain(st):
    st.model = "continuum"
    fig1 = wispsim.preset("fig1")
    beam = fig1.with_overrides({"model": "continuum", "name": "fig1-modified", "description":
                                f"fig1 with model changed. The preset: {fig1.data['description']}"})
    assert st.errors == {} and st.scenario == beam
    assert st.result.summary["model"] == "continuum"
    # streamed in windows: equal to the one-shot run up to round-off
    assert st.result.summary["peak_root_moment_Nm"] == pytest.approx(
        wispsim.simulate(beam).summary["peak_root_moment_Nm"], rel=1e-12)
    assert any("link_length_m" in f and "not used" in f for f in st.result.summary["flags"])
    assert json.loads(st.url_query()["s"])["model"] == "continuum"
    st.preset = "fig2"
    assert st.model == "linear" and st.scenario == wispsim.preset("fig2")


def test_chain_runs_carry_the_beams_peaks_and_the_overlay_is_the_beam_on_the_same_scenario(st):
    s = st.result.summary
    beam = wispsim.simulate(wispsim.preset("fig1").with_overrides({"model": "continuum"})).summary
    assert s["beam_peak_root_moment_Nm"] == beam["peak_root_moment_Nm"]
    assert s["discretization_error"]["root_moment"] == pytest.approx(
        s["peak_root_moment_Nm"] / beam["peak_root_moment_Nm"] - 1, rel=1e-12)
    assert st.beam_result is None  # off by default: no extra work per update
    st.overlay_beam = True
    assert st.beam_result.summary["model"] == "continuum"
    assert st.beam_result.summary["peak_root_moment_Nm"] == beam["peak_root_moment_Nm"]
    assert np.array_equal(st.beam_result.t, st.result.t)
    st.omega1_deg_s = 2.0  # the overlay follows the scenario
    assert st.beam_result.scenario == st.scenario.with_overrides({"model": "continuum"})
    st.model = "continuum"  # a beam run has no beam overlay
    assert st.result.summary["model"] == "continuum" and st.beam_result is None
    st.model = "linear"
    assert st.beam_result is not None
    st.overlay_beam = False
    assert st.beam_result is None
