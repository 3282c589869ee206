"""Bad input as a user types it: every message names the field, the value and the allowed range, and a
refused option leaves nothing behind (no output file, no cluster)."""

from __future__ import annotations

import importlib
import json
import math

import pytest

import wispsim
from wispsim import Scenario, ScenarioError
from wispsim.cli import main


@pytest.mark.parametrize("raw,field,value,allowed", [
    ({"deployment": {"v_max_m_s": "abc"}}, "deployment.v_max_m_s", "'abc'", "(allowed > 0 and <= 100 m/s)"),
    ({"deployment": {"v_max_m_s": True}}, "deployment.v_max_m_s", "True", "(allowed > 0 and <= 100 m/s)"),
    ({"deployment": {"v_max_m_s": None}}, "deployment.v_max_m_s", "None", "(allowed > 0 and <= 100 m/s)"),
    ({"deployment": {"v_max_m_s": [1]}}, "deployment.v_max_m_s", "[1]", "(allowed > 0 and <= 100 m/s)"),
    ({"deployment": {"v_max_m_s": math.nan}}, "deployment.v_max_m_s", "nan", "(allowed > 0 and <= 100 m/s)"),
    ({"deployment": {"hold_s": -math.inf}}, "deployment.hold_s", "-inf", "(allowed >= 0 and <= 100000 s)"),
    ({"deployment": {"duration_s": "900"}}, "deployment.duration_s", "'900'", "(allowed > 0 and <= 100000 s)"),
    ({"spin": {"omega_rad_s": [0.01, 0, None]}}, "spin.omega_rad_s[2]", "None",
     "(allowed >= -0.5 and <= 0.5 rad/s)"),
    ({"chain": {"damping_ratio": [0.05, "x", 0.05, 0.05]}}, "chain.damping_ratio[1]", "'x'",
     "(allowed >= 0 and <= 0.99)"),
    ({"spin": {"kind": "table", "table_t_s": [0, "a"], "table_omega_rad_s": [[0, 0, 0], [0, 0, 0]]}},
     "spin.table_t_s[1]", "'a'", "(allowed >= -100000 and <= 100000 s)"),
])
def test_a_value_of_the_wrong_type_names_the_allowed_range(raw, field, value, allowed):
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(raw)
    (got_field, message), = info.value.errors
    assert got_field == field
    assert f"value {value} " in message and message.endswith(allowed)


def test_overrides_give_the_same_message_as_a_file(tmp_path, capsys):
    """``--set`` and a scenario file go through one validator: one line, field, value, range, exit 2."""
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"deployment": {"v_max_m_s": "fast"}}))
    assert main(["run", str(path), "--out", str(tmp_path / "a.csv")]) == 2
    from_file = capsys.readouterr().err
    assert main(["run", "fig1", "--out", str(tmp_path / "b.csv"), "--set", "deployment.v_max_m_s=fast"]) == 2
    from_set = capsys.readouterr().err
    expected = "wispsim: error: deployment.v_max_m_s: value 'fast' is not a number (allowed > 0 and <= 100 m/s)\n"
    assert from_file == from_set == expected
    assert not (tmp_path / "a.csv").exists() and not (tmp_path / "b.csv").exists()


SPEC = {"base": "fig1", "axes": [{"field": "deployment.duration_s", "values": [1000]}]}


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_negative_worker_count_is_refused_before_the_output_is_opened(tmp_path, capsys, suffix):
    """Refused after opening, the empty output would block the corrected command ("already exists")."""
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(SPEC))
    out = tmp_path / f"out{suffix}"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "-1"]) == 2
    err = capsys.readouterr().err
    assert err == "wispsim: error: --workers: value -1 is not an integer >= 0 (0: in-process; N: N worker processes)\n"
    assert not out.exists()
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "0"]) == 0
    assert out.exists()


@pytest.mark.parametrize("workers", [-1, 1.5, True])
def test_limit_refuses_a_bad_worker_count_without_starting_a_cluster(monkeypatch, workers):
    """``LocalCluster(n_workers=-1)`` never returns: ``wispsim limit --workers -1`` used to hang."""
    run = importlib.import_module("wispsim.sweep.run")  # wispsim.sweep is also the name of the function

    def no_cluster(*args, **kwargs):
        raise AssertionError(f"a LocalCluster was started with {args} {kwargs}")

    monkeypatch.setattr(run, "local_cluster", no_cluster)
    with pytest.raises(ValueError) as info:
        wispsim.limit("fig1", "deployment.duration_s", (50, 1500), ["linear_valid"], workers=workers)
    assert str(info.value) == (f"--workers: value {workers!r} is not an integer >= 0 "
                               "(0: in-process; N: N worker processes)")


def test_a_spec_file_whose_base_is_not_a_file_names_the_path_it_looked_for(tmp_path, capsys):
    """In a spec file a base that is no preset is a path relative to the spec (docs/sweeps.md):
    a mistyped one is reported as the file it is not, not only as an unknown preset."""
    (tmp_path / "sub").mkdir()
    spec = tmp_path / "sub" / "spec.json"
    spec.write_text(json.dumps({**SPEC, "base": "../mybase.json"}))
    out = tmp_path / "out.csv"
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    looked_for = str(tmp_path / "sub" / "../mybase.json")
    assert capsys.readouterr().err == (
        "wispsim: error: base: '../mybase.json' is neither a preset (fig1, fig2, fig4, fig5, fig6) nor a scenario "
        f"file ({looked_for!r} is not a file; a path is relative to the spec file)\n")
    assert not out.exists()
    (tmp_path / "mybase.json").write_text(wispsim.preset("fig1").to_json())
    assert main(["sweep", str(spec), "--out", str(out)]) == 0


@pytest.mark.parametrize("raw,field,message", [
    ({"chain": {"modes": 3}}, "chain.modes",
     "value 3 must be even (nu/2 modes per principal plane; allowed 2, 4, ..., 16)"),
    ({"spin": {"table_t_s": 5}}, "spin.table_t_s", "value 5 is not a list of rows (allowed at most 10000)"),
    ({"spin": {"table_omega_rad_s": [[0, 0, 0]] * 10001}}, "spin.table_omega_rad_s",
     "10001 rows, over the cap of 10000"),
])
def test_messages_of_the_other_rules_say_what_is_allowed(raw, field, message):
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(raw)
    assert info.value.errors == [(field, message)]


def test_set_gives_a_text_field_the_text_as_typed(capsys):
    """``--set`` parses its value as JSON; a name or description that reads as a number stays text
    (it was refused: "name: value 2024 is not a string"), a JSON string is still unquoted."""
    assert main(["scenario", "fig1", "--set", "name=2024", "--set", "description=1.5",
                 "--set", "deployment.profile=smooth"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert (data["name"], data["description"], data["deployment"]["profile"]) == ("2024", "1.5", "smooth")
    assert main(["scenario", "fig1", "--set", 'name="fig1 fast"']) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "fig1 fast"
    assert main(["scenario", "fig1", "--set", "deployment.hold_s=abc"]) == 2  # a number field keeps its check
    assert capsys.readouterr().err == ("wispsim: error: deployment.hold_s: value 'abc' is not a number "
                                       "(allowed >= 0 and <= 100000 s)\n")
