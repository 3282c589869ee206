"""The Limits card's logic without a browser: both searches, the answers, the click that loads the
limiting scenario. The limits are checked by direct simulate() runs on either side of the bracket."""

from __future__ import annotations

import asyncio
import math
import sys
from pathlib import Path

import pytest

import wispsim
from wispsim.sweep import build_scenario

APP = Path(__file__).resolve().parents[1] / "app"
if str(APP) not in sys.path:
    sys.path.insert(0, str(APP))

import limits_view  # noqa: E402


def short_fig1():
    return wispsim.preset("fig1").with_overrides({"deployment.hold_s": 60.0})


def safe(scenario, margin):
    s = wispsim.simulate(scenario).summary
    return s["root_moment_ratio"] <= margin and bool(s["linear_valid"])


def test_both_limits_hold_either_side_and_a_click_loads_the_limiting_scenario(monkeypatch):
    monkeypatch.setattr(limits_view, "POLL_S", 0.002)  # polls while it runs, however fast the runs are
    loaded = []
    view = limits_view.limits_panel(short_fig1, loaded.append)
    seen = []
    real_refresh = view.refresh

    def refresh():
        real_refresh()
        seen.append((view.progress.value, view.running))

    view.refresh = refresh
    asyncio.run(view._on_click())  # the button's handler: a worker thread, polled
    assert not view.running and not view.error and view.button.disabled is False
    assert any(running and 0 < p < 100 for p, running in seen), seen  # progress while it ran
    assert seen[-1][0] == 100
    base = short_fig1()
    for key, field in (("duration", "deployment.duration_s"), ("rate", "spin.rate_deg_s")):
        q, res = view.results[key]
        assert res.status == "limit", res.message
        assert view.loads[key].disabled is False
        view.load(key)
        scn = loaded[-1]
        assert "limit" not in scn.data["name"] and scn.data["name"].startswith("fig1 · ")
        at_limit = build_scenario(base.to_dict(), {field: res.limit})
        named = {"name": None, "description": None}
        assert scn.to_dict() | named == at_limit.to_dict() | named  # exactly the limit
        assert safe(scn, 1.0)  # direct runs: the limit is safe, the first unsafe value is not
        assert not safe(build_scenario(base.to_dict(), {field: res.first_unsafe}), 1.0)
        lo, hi = res.between
        assert abs(res.first_unsafe - res.limit) <= 0.005 * (hi - lo) * (1 + 1e-9)
    assert view.results["duration"][1].limit < base.deployment["t_max_s"]
    d = loaded[0].deployment["duration_s"]
    w = math.degrees(math.hypot(*loaded[1].spin["omega_rad_s"]))
    assert f"{d:.4g} s" in view.lines["duration"].object and f"{w:.4g} deg/s" in view.lines["rate"].object
    assert "Shortest deployment" in view.lines["duration"].object


def test_a_margin_moves_the_limit_and_a_fixed_length_has_no_duration_to_shorten():
    view = limits_view.limits_panel(short_fig1, lambda s: None)
    view.margin.value = 0.5
    view.compute()
    view.refresh()
    q, res = view.results["duration"]
    assert res.status == "limit" and "M ≤ allowable × 0.5" in view.status.object
    scn = view.limiting_scenario("duration")
    assert "allowable × 0.5" in scn.data["name"]
    assert scn.data["description"] == f"{scn.data['name']}. The base: {short_fig1().data['description']}"
    assert safe(scn, 0.5) and not safe(build_scenario(short_fig1().to_dict(), {q["field"]: res.first_unsafe}), 0.5)
    assert not safe(scn, 0.4)  # the margin was used: the limit sits near M = 0.5 allowable

    fixed = short_fig1().with_overrides({"deployment.operation": "fixed", "deployment.initial_length_m": 150.0})
    view = limits_view.limits_panel(lambda: fixed, lambda s: None)
    view.compute()
    view.refresh()
    assert view.results["duration"][1] is None and "fixed length" in view.lines["duration"].object
    assert view.loads["duration"].disabled is True
    q, res = view.results["rate"]
    scn = view.limiting_scenario("rate")  # the limit, or the fast end when the whole range is safe
    if res.status == "all_safe":
        assert "whole range" in view.lines["rate"].object
        assert math.degrees(math.hypot(*scn.spin["omega_rad_s"])) == pytest.approx(limits_view.RATE_MAX_DEG_S)
        assert safe(scn, 1.0)
    else:
        assert res.status == "limit" and safe(scn, 1.0)


def test_an_invalid_scenario_on_screen_is_reported_not_raised():
    view = limits_view.limits_panel(lambda: None, lambda s: None)
    view.compute()
    view.refresh()
    assert "not valid" in view.status.object and not view.running
    assert all(b.disabled for b in view.loads.values())
    assert view.__panel__() is view.__panel__()
