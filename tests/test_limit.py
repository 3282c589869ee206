"""Limits (wispsim.limit): the bracket checked by direct runs, a resonance band that fools a plain
bisection, the three statuses, bad requirements, and the same answer on a real Dask cluster."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq

import wispsim
from wispsim.cli import main
from wispsim.limit import limit, parse_requirement
from wispsim.result import Result
from wispsim.scenario import ScenarioError
from wispsim.sweep import build_scenario

REQ = ["peak_root_moment_Nm<=135", "linear_valid"]


def fig1_smooth(rate_deg_s=2.0):
    """Fig. 1 with the smooth profile at a given spin rate and a short hold (quick runs)."""
    base = wispsim.preset("fig1")
    w = rate_deg_s * math.pi / 180
    return base.with_overrides({"deployment.profile": "smooth", "deployment.hold_s": 100.0,
                                "spin.omega_rad_s": [w, 0.0, 0.0]})


def meets(summary) -> bool:
    return summary["peak_root_moment_Nm"] <= 135 and summary["linear_valid"]


def test_limit_is_bracketed_by_direct_runs():
    sc = fig1_smooth()
    res = limit(sc, "deployment.duration_s", (200, 800), REQ, scan=11)
    assert res.status == "limit" and res.safe_end == "high"  # long deployments are gentle
    assert res.limit == res.last_safe and res.first_unsafe < res.last_safe
    assert res.last_safe - res.first_unsafe <= 0.005 * 600 * (1 + 1e-12)
    run = lambda d: wispsim.simulate(sc.with_overrides({"deployment.duration_s": d})).summary  # noqa: E731
    at_limit, beyond = run(res.last_safe), run(res.first_unsafe)
    assert meets(at_limit) and not meets(beyond)
    assert at_limit["peak_root_moment_Nm"] == res.summary["peak_root_moment_Nm"]
    assert "peak_root_moment_Nm<=135" in res.failed[0]
    # every value between the limit and the safe end is safe: direct runs off the scan's grid
    for d in np.linspace(res.last_safe, 800, 7)[1:]:
        assert meets(run(float(d))), d
    assert res.runs == 11 + 5 + 1  # the scan, bisection from 60 s to <= 3 s, the summary at the limit


# --- a resonance band inside the range (a known response put in place of the model's summary) ------
def band(h):
    """A response with a rising trend and a resonance peak at h = 3 (unsafe above 1)."""
    return 0.11 * h + 0.8 * math.exp(-((h - 3.0) / 1.0) ** 2)


def known_response(self):
    h = self.scenario.deployment["hold_s"]
    r = band(h)
    return {"peak_tip_x_m": 0.0, "peak_tip_y_m": r, "peak_tip_deflection_m": r, "peak_root_moment_Nm": 135 * r,
            "root_moment_ratio": r, "peak_link_rotation_rad": 0.0, "linear_valid": True,
            "deployment_duration_s": 1000.0}


def plain_bisection(fn, lo, hi, tol):
    """Bisection between a safe lo and an unsafe hi: the answer if the response were monotone."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fn(mid) <= 1 else (lo, mid)
    return lo


@pytest.fixture
def resonance(monkeypatch):
    monkeypatch.setattr(Result, "summary", property(known_response))
    return wispsim.preset("fig1").with_overrides({"output.dt_s": 10.0})


def test_resonance_band_found_where_bisection_alone_is_wrong(resonance):
    truth = brentq(lambda h: band(h) - 1.0, 0.0, 3.0)  # first crossing from the safe end (h ~ 2.6)
    naive = plain_bisection(band, 0.0, 10.0, 0.05)  # jumps the band: ~9.1 where the trend crosses 1
    assert abs(naive - brentq(lambda h: band(h) - 1.0, 5.0, 10.0)) < 0.05 and naive > truth + 5
    res = limit(resonance, "deployment.hold_s", (0, 10), ["root_moment_ratio<=1"])
    assert res.status == "limit" and res.safe_end == "low"
    assert res.last_safe <= truth <= res.first_unsafe and res.first_unsafe - res.last_safe <= 0.05 + 1e-12
    assert res.summary["root_moment_ratio"] == band(res.limit) <= 1
    assert res.scan == {"points": 21, "spacing": 0.5}


def test_both_ends_safe_with_an_unsafe_band_inside(resonance):
    res = limit(resonance, "deployment.hold_s", (0, 5), ["root_moment_ratio<=1"], scan=11)
    assert band(0) < 1 and band(5) < 1
    assert res.status == "limit" and res.safe_end == "low" and "safe again" in res.message
    hi = limit(resonance, "deployment.hold_s", (0, 5), ["root_moment_ratio<=1"], scan=11, safe_end="high")
    truth_hi = brentq(lambda h: band(h) - 1.0, 3.0, 5.0)
    assert hi.first_unsafe <= truth_hi <= hi.last_safe  # from the high end: the band's upper edge


def test_all_safe_and_none_safe_are_answers(resonance):
    res = limit(resonance, "deployment.hold_s", (0, 1.5), ["root_moment_ratio<=1"], scan=5)
    assert res.status == "all_safe" and res.limit is None and res.message == "the whole range is safe"
    assert res.worst["value"] == 1.5 and res.worst["root_moment_ratio"] == band(1.5)  # the nearest to failing
    res = limit(resonance, "deployment.hold_s", (9.5, 10), ["root_moment_ratio<=1"], scan=5)
    assert res.status == "none_safe" and res.message == "no safe value in range" and res.runs == 5
    assert res.worst["value"] == 10.0


# --- bad input --------------------------------------------------------------------------------------
@pytest.mark.parametrize("req, words", [
    ("root_moment<=1", "unknown key 'root_moment'"),
    ("root_moment_ratio<1", "malformed"),
    ("root_moment_ratio<=half", "not a finite number"),
    ("linear_valid>=1", "yes/no key"),
    ("root_moment_ratio", "needs a bound"),
    ("", "malformed"),
])
def test_bad_requirements_exit_2_with_the_valid_keys(req, words, capsys):
    rc = main(["limit", "fig1", "--field", "spin.rate_deg_s", "--between", "0.5", "2", "--require", "linear_valid",
               "--require", req])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("wispsim: error: require[1]:"), err
    assert words in err[0] and "root_moment_ratio" in err[0] and "linear_valid" in err[0]
    with pytest.raises(ScenarioError, match=words):
        parse_requirement(req)


@pytest.mark.parametrize("field, between, words", [
    ("deployment.profile", (0, 1), "not a number"),
    ("deployment.durations", (0, 1), "unknown field"),
    ("spin.rate_deg_s", (1, 1), "empty"),
    ("spin.rate_deg_s", (-1, 1), "spin.rate_deg_s"),  # the validator refuses an end: input error, not unsafe
])
def test_bad_field_or_range_is_refused(field, between, words):
    with pytest.raises(ScenarioError, match=words):
        limit("fig1", field, between, ["linear_valid"])


def test_cli_writes_the_answer_as_json(tmp_path, capsys):
    sc = tmp_path / "sc.json"
    sc.write_text(fig1_smooth(1.0).to_json())
    out = tmp_path / "limit.json"
    assert main(["limit", str(sc), "--field", "deployment.duration_s", "--between", "100", "400", "--scan", "7",
                 "--require", "peak_root_moment_Nm<=135", "--require", "linear_valid", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    ans = json.loads(out.read_text())
    assert {"status", "limit", "last_safe", "first_unsafe", "summary", "runs"} <= set(ans)
    assert ans["status"] == "limit" and ans["limit"] == ans["last_safe"] > ans["first_unsafe"]
    assert ans["summary"]["peak_root_moment_Nm"] <= 135 and ans["runs"] == 7 + 6 + 1
    assert f"{ans['limit']:.6g}" in text and "7 values 50 apart" in text


def test_limit_on_a_dask_cluster_equals_in_process():
    distributed = pytest.importorskip("distributed")
    sc = fig1_smooth(1.0)
    here = limit(sc, "deployment.duration_s", (100, 400), REQ, scan=5)
    with distributed.LocalCluster(n_workers=1, processes=True, threads_per_worker=1, dashboard_address=None,
                                  scheduler_kwargs={"dashboard_address": ":0"}) as cluster:
        there = limit(sc, "deployment.duration_s", (100, 400), REQ, scan=5, scheduler=cluster.scheduler_address)
    a, b = here.to_dict(), there.to_dict()
    a["summary"].pop("compute_time_s"), b["summary"].pop("compute_time_s")
    assert a == b and here.status == "limit"


def test_spin_rate_limit_of_the_continuous_beam_is_bracketed_by_direct_runs():
    sc = wispsim.preset("fig1").with_overrides({"model": "continuum", "deployment.hold_s": 100.0})
    res = limit(sc, "spin.rate_deg_s", (1.0, 8.0), ["root_moment_ratio<=0.5"], scan=8)
    assert res.status == "limit" and res.safe_end == "low" and res.summary["model"] == "continuum"
    assert res.first_unsafe - res.last_safe <= 0.005 * 7 * (1 + 1e-12)
    run = lambda r: wispsim.simulate(build_scenario(sc.to_dict(), {"spin.rate_deg_s": r})).summary  # noqa: E731
    assert run(res.last_safe)["root_moment_ratio"] <= 0.5 < run(res.first_unsafe)["root_moment_ratio"]
    assert all(run(r)["root_moment_ratio"] <= 0.5 for r in np.linspace(1.0, res.last_safe, 4))
