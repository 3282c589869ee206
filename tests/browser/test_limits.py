"""The Limits card in headless Chromium: it answers for the scenario on screen, and a click loads the
limiting scenario into the dashboard (the summary then shows that scenario's peak M)."""

from __future__ import annotations

import pytest
from harness import shown_peak

import wispsim
from wispsim.sweep import build_scenario

pytestmark = pytest.mark.browser
TIMEOUT_MS = 90_000  # a hang detector


def test_the_limits_card_answers_and_its_click_loads_the_limiting_scenario(app):
    app.open()
    page = app.page
    page.locator(".ws-limits-run button").first.click()
    duration = page.locator(".ws-limits-duration").get_by_text("Shortest deployment:").first  # in its shadow root
    duration.wait_for(timeout=TIMEOUT_MS)
    page.locator(".ws-limits-rate").get_by_text("Highest spin rate:").first.wait_for(timeout=TIMEOUT_MS)
    fig1 = wispsim.preset("fig1")
    want = wispsim.limit(fig1, "deployment.duration_s", between=(10.0, fig1.deployment["t_max_s"]),
                         require=["root_moment_ratio<=1", "linear_valid"])
    assert want.status == "limit" and f"{want.limit:.4g} s" in duration.inner_text()
    load = page.locator(".ws-limits-load-duration button").first
    assert load.is_enabled()
    load.click()
    app.wait_peak_is(shown_peak(build_scenario(fig1.to_dict(), {"deployment.duration_s": want.limit})))
    page.get_by_text("Loaded from the limits").first.wait_for(timeout=TIMEOUT_MS)
    assert app.errors() == [], app.errors()
