"""Sweeps (wispsim.sweep): spec validation, failing rows, resume, and a REAL local Dask cluster.

The Dask tests start a LocalCluster of 2 single-threaded worker processes once for the module
(not mocked) and check that it gives exactly the floats of the in-process back end.
"""

from __future__ import annotations

import importlib
import json
import math

import numpy as np
import pandas as pd
import pytest

import wispsim
from wispsim.cli import main
from wispsim.scenario import ScenarioError

sw = importlib.import_module("wispsim.sweep")  # the package, even if wispsim/__init__ binds the name to the function
sweep_run = importlib.import_module("wispsim.sweep.run")

DEG = math.pi / 180

# Small and quick: 3 durations x 2 spin rates of Fig. 1 with a short hold.
GRID = {"base": "fig1", "set": {"deployment.hold_s": 60.0},
        "axes": [{"field": "deployment.duration_s", "values": [700.0, 1000.0, 1300.0]},
                 {"field": "spin.rate_deg_s", "range": [0.5, 1.5], "count": 2}]}

# Row 0 runs; row 1 is valid but diverges in simulation (axial spin beyond the first bending
# frequency of a soft boom: non-finite state); row 2 is rejected by the validator (|w3| > 0.5 rad/s).
FAILING = {"base": "fig1", "set": {"boom.EI_Nm2": 100.0, "deployment.hold_s": 45000.0, "output.dt_s": 10.0},
           "axes": [{"field": "spin.omega_rad_s", "values": [[DEG, 0, 0], [1e-3, 0, 0.5], [1e-3, 0, 0.6]]}]}


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None,
                                  scheduler_kwargs={"dashboard_address": ":0"}) as c:  # no fixed port 8787
        yield c


def assert_same_rows(a, b):
    """Two runs of one sweep in different chunks: equal to round-off. A chunk's scenarios that
    differ only in the spin are computed as one batch (``wispsim.simulate_batch``), and BLAS rounds
    a row's products differently with its place in the batch: measured 3e-15 relative on Fig. 1."""
    pd.testing.assert_frame_equal(a, b, check_exact=False, rtol=1e-12, atol=0)


def write_spec(tmp_path, spec, name="spec.json"):
    path = tmp_path / name
    path.write_text(json.dumps(spec))
    return str(path)


# --- the Dask back end against the in-process one -------------------------------------------------
def test_dask_results_equal_inprocess_to_round_off(cluster):
    local = sw.sweep(GRID, workers=0)
    remote = sw.sweep(GRID, scheduler=cluster.scheduler_address, chunk_size=2)  # 3 tasks over 2 workers
    assert len(local) == 6 and (local["status"] == "ok").all()
    assert_same_rows(local, remote)
    # the table really is the sweep: axis values in grid order, metrics of the scenario at each row
    assert list(local["deployment.duration_s"]) == [700.0, 700.0, 1000.0, 1000.0, 1300.0, 1300.0]
    assert list(local["spin.rate_deg_s"]) == [0.5, 1.5] * 3
    one = wispsim.simulate(sw.parse_spec(GRID).scenario(3)).summary
    assert local.loc[3, "peak_root_moment_Nm"] == one["peak_root_moment_Nm"]
    assert local.loc[3, "root_moment_ratio"] == one["root_moment_ratio"]
    xs, ys, Z = sw.envelope_grid(local, "deployment.duration_s", "spin.rate_deg_s", "root_moment_ratio")
    assert list(xs) == [700.0, 1000.0, 1300.0] and list(ys) == [0.5, 1.5] and Z[1, 1] == one["root_moment_ratio"]


@pytest.mark.parametrize("model", ["linear", "continuum"])
def test_every_row_is_bit_for_bit_a_one_by_one_simulate(model):
    spec = {"base": "fig1", "set": {"deployment.hold_s": 60.0, "model": model},
            "axes": [{"field": "deployment.duration_s", "values": [700.0, 1300.0]},
                     {"field": "spin.tilt", "values": [0.0, 0.4]}]}
    df = sw.sweep(spec, workers=0, chunk_size=3)  # two chunks: 3 rows, then 1
    parsed = sw.parse_spec(spec)
    for row in range(parsed.n_rows):
        one = wispsim.simulate(parsed.scenario(row)).summary
        assert one["model"] == model
        for c in sweep_run.METRIC_COLUMNS + ("deployment_duration_s",):
            assert df.loc[row, c] == one[c], (row, c)
        assert df.loc[row, "linear_valid"] == one["linear_valid"]


def test_failing_scenarios_are_rows_not_crashes_on_both_back_ends(cluster):
    local = sw.sweep(FAILING, workers=0)
    remote = sw.sweep(FAILING, scheduler=cluster.scheduler_address, chunk_size=1)
    pd.testing.assert_frame_equal(local, remote, check_exact=True)
    assert list(local["status"]) == ["ok", "error", "error"]
    assert local.loc[0, "error"] == "" and local.loc[0, "peak_root_moment_Nm"] > 0
    assert "non-finite state" in local.loc[1, "error"]  # raised in simulation
    assert local.loc[2, "error"].startswith("ScenarioError: spin.omega_rad_s[2]")  # rejected by the validator
    assert local.loc[1:, "peak_root_moment_Nm"].isna().all() and local.loc[1:, "linear_valid"].isna().all()


def test_a_client_that_is_not_the_default_runs_the_sweep_on_its_own(cluster):
    """The runner waits on its own client's futures: a Client made with set_as_default=False (as the
    app's are) runs the sweep with no ``client.as_current()`` around it and no default client."""
    import distributed

    with distributed.Client(cluster, set_as_default=False) as client:
        with pytest.raises(ValueError, match="No clients found"):
            distributed.default_client()  # nothing to fall back on
        remote = sw.sweep(GRID, scheduler=client, chunk_size=2)
        assert client.status == "running"  # the caller's client, left open for the caller
    assert_same_rows(sw.sweep(GRID, workers=0), remote)


def test_cli_on_dask_scheduler_writes_parquet_and_resumes(cluster, tmp_path):
    spec = write_spec(tmp_path, GRID)
    out = tmp_path / "grid.parquet"
    assert main(["sweep", spec, "--out", str(out), "--scheduler", cluster.scheduler_address]) == 0
    table = pd.read_parquet(out)  # a directory of part files, read as one table
    assert sorted(table["row"]) == list(range(6)) and (table["status"] == "ok").all()
    parts = sorted(p.name for p in out.glob("part-*.parquet"))
    assert main(["sweep", spec, "--out", str(out), "--scheduler", cluster.scheduler_address, "--resume"]) == 0
    assert sorted(p.name for p in out.glob("part-*.parquet")) == parts  # nothing re-run, nothing written


def test_workers_starts_its_own_local_cluster():
    spec = {"base": "fig1", "set": {"deployment.hold_s": 60.0},
            "axes": [{"field": "spin.tilt", "values": [0.0, 0.3]}]}
    pd.testing.assert_frame_equal(sw.sweep(spec, workers=1), sw.sweep(spec, workers=0), check_exact=True)


# --- resume -------------------------------------------------------------------------------------
def test_cli_resume_skips_finished_rows(tmp_path, monkeypatch, capsys):
    spec = write_spec(tmp_path, GRID)
    out = tmp_path / "grid.csv"
    assert main(["sweep", spec, "--out", str(out), "--workers", "0"]) == 0
    full = pd.read_csv(out)
    assert len(full) == 6
    # Simulate an interruption after 3 rows, mid-way through writing the 4th line; mark the kept
    # rows so that a re-run of them would show.
    lines = out.read_text().splitlines(keepends=True)
    i_moment = lines[0].strip().split(",").index("peak_root_moment_Nm")
    marked = []
    for line in lines[1:4]:
        f = line.rstrip("\n").split(",")
        f[i_moment] = "-1.0"
        marked.append(",".join(f) + "\n")
    out.write_text(lines[0] + "".join(marked) + lines[4][:25])
    ran = []
    real = sweep_run.run_chunk
    monkeypatch.setattr(sweep_run, "run_chunk", lambda base, items: ran.extend(r for r, _ in items) or real(base, items))
    capsys.readouterr()
    assert main(["sweep", spec, "--out", str(out), "--workers", "0", "--resume"]) == 0
    assert sorted(ran) == [3, 4, 5]  # only the missing rows were simulated
    assert "3 from the existing file, 3 run" in capsys.readouterr().out
    again = pd.read_csv(out)
    assert sorted(again["row"]) == list(range(6))  # the partial line is gone, no duplicates
    again = again.set_index("row").sort_index()
    assert (again.loc[[0, 1, 2], "peak_root_moment_Nm"] == -1.0).all()  # finished rows untouched
    full = full.set_index("row")
    pd.testing.assert_frame_equal(again.loc[[3, 4, 5]], full.loc[[3, 4, 5]], check_exact=True)


def test_interrupted_sweep_keeps_finished_rows_and_resume_completes_it(tmp_path):
    out = tmp_path / "grid.parquet"
    calls = []

    def stop_after_two(done, total):
        calls.append(done)
        return done < 2  # stop once 2 rows are finished (as if interrupted)

    part = sw.sweep(GRID, workers=0, out=out, progress=stop_after_two, chunk_size=2)
    assert len(part) == 2 and part.attrs["rows_not_run"] == 4
    assert sorted(pd.read_parquet(out)["row"]) == [0, 1]
    resumed = sw.sweep(GRID, workers=0, out=out, resume=True)
    assert resumed.attrs["rows_resumed"] == 2 and resumed.attrs["rows_run"] == 4
    assert_same_rows(resumed, sw.sweep(GRID, workers=0))


def test_resume_refuses_output_of_a_different_spec(tmp_path, capsys):
    out = tmp_path / "grid.csv"
    assert main(["sweep", write_spec(tmp_path, GRID), "--out", str(out), "--workers", "0"]) == 0
    other = json.loads(json.dumps(GRID))
    other["axes"][0]["values"] = [700.0, 1000.0, 1400.0]
    capsys.readouterr()
    assert main(["sweep", write_spec(tmp_path, other, "other.json"), "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "different sweep spec" in err and len(err.strip().splitlines()) == 1
    # and an existing output is not overwritten without --resume
    assert main(["sweep", write_spec(tmp_path, GRID), "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err


# --- the spec -----------------------------------------------------------------------------------
@pytest.mark.parametrize("spec, field, words", [
    ({"base": "fig9", "axes": [{"field": "deployment.duration_s", "values": [900]}]}, "base", "unknown preset"),
    ({"base": "fig1", "axes": [{"field": "deployment.durations", "values": [900]}]}, "axes[0].field",
     "'deployment.durations'"),
    ({"base": "fig1", "axes": [{"field": "spin.tilt", "range": [0, 1]}]}, "axes[0].count", "missing"),
    ({"base": "fig1", "axes": [{"field": "spin.tilt", "range": [1, 0], "count": 3}]}, "axes[0].range", "greater"),
    ({"base": "fig1", "axes": [{"field": "spin.rate_deg_s", "range": [0, 1], "count": 3, "scale": "log"}]},
     "axes[0].range", "lo > 0"),
    ({"base": "fig1", "axes": [{"field": "deployment.profile", "range": [0, 1], "count": 3}]}, "axes[0].range",
     "not numeric"),
    ({"base": "fig1", "axes": [{"field": "spin.tilt", "values": []}]}, "axes[0].values", "non-empty"),
    ({"base": "fig1", "axes": []}, "axes", "non-empty"),
    ({"base": "fig1", "axes": [{"field": "spin.tilt", "values": [0]}], "mode": "random"}, "samples", "missing"),
    ({"base": "fig1", "axes": [{"field": "spin.tilt", "values": [0]}], "mode": "sobol"}, "mode", "grid, random"),
    ({"base": "fig1", "axes": [{"field": "spin.tilt", "values": [0]}], "samples": 50}, "samples",
     "value 50 is used by mode random only (this spec's mode is grid)"),
    ({"base": "fig1", "axes": [{"field": "spin.tilt", "values": [0]}], "mode": "grid", "seed": 3}, "seed",
     "used by mode random only"),
    ({"base": "fig1", "axes": [{"field": "spin.tilt", "values": [0]}], "sed": 1}, "sed", "unknown key"),
    ({"base": "fig1", "set": {"deployment.hold_s": -5}, "axes": [{"field": "spin.tilt", "values": [0]}]},
     "set.deployment.hold_s", "out of range"),
    ({"base": {"chain": {"modes": 3}}, "axes": [{"field": "spin.tilt", "values": [0]}]}, "base.chain.modes", "even"),
    ({"base": "fig1", "axes": [{"field": "deployment.duration_s", "range": [600, 2000], "count": 400},
                               {"field": "spin.rate_deg_s", "range": [0.25, 2], "count": 400}]}, "axes", "cap"),
])
def test_spec_errors_name_the_field(spec, field, words):
    with pytest.raises(ScenarioError) as info:
        sw.parse_spec(spec)
    assert field in [f for f, _ in info.value.errors], info.value.errors
    assert any(words in m for f, m in info.value.errors if f == field), info.value.errors


def test_cap_is_a_parameter_and_cli_prints_one_line_per_error(tmp_path, capsys):
    with pytest.raises(ScenarioError, match="over the cap of 5"):
        sw.sweep(GRID, cap=5)
    bad = {"base": "fig1", "axes": [{"field": "spin.omega", "values": [1]}]}
    assert main(["sweep", write_spec(tmp_path, bad), "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wispsim: error: axes[0].field: unknown field 'spin.omega'")
    assert not (tmp_path / "x.csv").exists()
    assert main(["sweep", write_spec(tmp_path, GRID), "--out", str(tmp_path / "x.txt")]) == 2
    assert ".csv or .parquet" in capsys.readouterr().err


def test_pseudo_fields_map_onto_omega():
    fig5 = wispsim.preset("fig5").spin["omega_rad_s"]  # |w| = 1 deg/s, w3 = 0.1 w1
    s = sw.build_scenario(wispsim.preset("fig5").to_dict(), {"spin.rate_deg_s": 2.0})
    w = np.array(s.spin["omega_rad_s"])
    assert np.linalg.norm(w) == pytest.approx(2 * DEG, rel=1e-14)
    assert w / np.linalg.norm(w) == pytest.approx(np.array(fig5) / np.linalg.norm(fig5), rel=1e-14)
    s = sw.build_scenario(wispsim.preset("fig1").to_dict(), {"spin.tilt": 0.6})
    w = np.array(s.spin["omega_rad_s"])
    assert np.linalg.norm(w) == pytest.approx(DEG, rel=1e-14)
    assert w == pytest.approx([0.8 * DEG, 0.0, 0.6 * DEG], rel=1e-14)
    both = sw.build_scenario(wispsim.preset("fig1").to_dict(), {"spin.tilt": 0.6, "spin.rate_deg_s": 0.5})
    assert both.spin["omega_rad_s"] == pytest.approx([0.4 * DEG, 0.0, 0.3 * DEG], rel=1e-14)
    with pytest.raises(ScenarioError) as info:
        sw.build_scenario(wispsim.preset("fig1").to_dict(), {"spin.rate_deg_s": -1})
    assert info.value.field == "spin.rate_deg_s"
    with pytest.raises(ScenarioError) as info:  # 40 deg/s is over the validator's rate cap
        sw.build_scenario(wispsim.preset("fig1").to_dict(), {"spin.rate_deg_s": 40})
    assert info.value.field.startswith("spin.omega_rad_s")


def test_random_mode_is_seeded_and_within_ranges():
    spec = {"base": "fig1", "mode": "random", "samples": 50, "seed": 7,
            "axes": [{"field": "deployment.duration_s", "range": [600, 2000]},
                     {"field": "spin.rate_deg_s", "range": [0.1, 3], "scale": "log"},
                     {"field": "deployment.profile", "values": ["paper", "smooth"]},
                     {"field": "chain.modes", "range": [2, 6]}]}
    a, b = sw.parse_spec(spec), sw.parse_spec(spec)
    rows = [a.overrides(i) for i in range(50)]
    assert rows == [b.overrides(i) for i in range(50)] and a.hash == b.hash
    assert all(600 <= r["deployment.duration_s"] <= 2000 and 0.1 <= r["spin.rate_deg_s"] <= 3 for r in rows)
    assert {r["deployment.profile"] for r in rows} == {"paper", "smooth"}
    assert {r["chain.modes"] for r in rows} <= {2, 3, 4, 5, 6} and all(isinstance(r["chain.modes"], int) for r in rows)
    assert sw.parse_spec(dict(spec, seed=8)).hash != a.hash


def test_example_spec_parses_and_its_first_rows_run():
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "sweep_duration_spin.json"
    spec = sw.load_spec(example)
    assert spec.fields == ["deployment.duration_s", "spin.rate_deg_s"] and spec.n_rows == 64
    for r in (0, spec.n_rows - 1):
        wispsim.simulate(spec.scenario(r))


def test_wispsim_sweep_is_the_entry_point():
    frame = wispsim.sweep({"base": "fig1", "set": {"deployment.hold_s": 60.0},
                           "axes": [{"field": "spin.tilt", "values": [0.0, 0.1]}]}, workers=0)
    assert list(frame["status"]) == ["ok", "ok"]
    assert frame["peak_tip_x_m"].iloc[1] > 0.1 > 1e-12 > frame["peak_tip_x_m"].iloc[0]  # axial spin whirls x1
