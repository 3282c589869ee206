"""The dashboard in headless Chromium against a real `panel serve app` (see conftest.py)."""

from __future__ import annotations

import csv
import html
import io
import json
import math
import re
import statistics
import subprocess
import sys
import time
import urllib.parse
import urllib.request
import zlib

import pytest
from conftest import AppPage
from harness import (FIND_BY_CLASS_JS, install_probe, omega1_peak, preset_peak, probe_result, reset_probe,
                     shown_peak, watch_summary)

import wispsim

pytestmark = pytest.mark.browser

BIN = __import__("pathlib").Path(sys.executable).parent
UPDATE_TIMEOUT_MS = 90_000  # a hang detector, not a latency limit (latency is measured and printed)


def _type_value(app, pname: str, value):
    box = app.page.locator(f".ws-w-{pname} input").first
    box.fill(str(value))
    box.press("Enter")


def _png_colours(path) -> int:
    """Distinct RGB colours in a PNG (Pillow if present, else a minimal zlib decoder)."""
    try:
        from PIL import Image
        with Image.open(path) as im:
            return len(im.convert("RGB").getcolors(maxcolors=1 << 24) or [])
    except ImportError:  # pragma: no cover
        data = open(path, "rb").read()
        pos, idat, width = 8, b"", 0
        while pos < len(data):
            n = int.from_bytes(data[pos:pos + 4], "big")
            kind = data[pos + 4:pos + 8]
            if kind == b"IHDR":
                width = int.from_bytes(data[pos + 8:pos + 12], "big")
            if kind == b"IDAT":
                idat += data[pos + 8:pos + 8 + n]
            pos += 12 + n
        raw = zlib.decompress(idat)
        # a sample of raw bytes is enough to tell blank from not blank
        return len({raw[i:i + 3] for i in range(0, min(len(raw), 4 * width * 400), 3)})


def _sources_summary(app):
    live = app.source("live")
    return live, len(live["t"])


# ---------------------------------------------------------------------------------------------------
def test_page_loads_offline_with_fig1_computed_and_no_console_errors(app, server, artifacts):
    app.open()
    assert app.errors() == [], app.errors()
    # Fig. 1 already computed: the summary and the plots' data
    assert app.peak_M_text() == preset_peak("fig1")
    live, n = _sources_summary(app)
    ref = wispsim.simulate(wispsim.preset("fig1"))
    assert n == len(ref.t)
    assert max(live["M"]) == pytest.approx(ref.summary["peak_root_moment_Nm"], rel=1e-12)
    assert live["length"][0] == pytest.approx(15.0) and live["length"][-1] == pytest.approx(150.0)
    boom = app.drawn_boom()
    assert boom and len(boom["z"]) >= 3  # all particles of the 3D view
    # offline: every request went to this server; the served HTML links no other host
    hosts = {urllib.parse.urlparse(u).hostname for u in app.requests if u.startswith("http")}
    assert hosts <= {"127.0.0.1"}, hosts
    html = urllib.request.urlopen(server["url"], timeout=30).read().decode()
    foreign = [u for u in re.findall(r"https?://[^\s\"'<>)]+", html) if "127.0.0.1" not in u and "localhost" not in u]
    assert not foreign, foreign
    # screenshots of the main view at laptop and desktop sizes, not blank
    app.page.wait_for_timeout(500)
    shot = artifacts / "main.png"
    app.page.screenshot(path=str(shot))
    assert shot.stat().st_size > 30_000
    assert _png_colours(shot) > 200
    app.page.set_viewport_size({"width": 1920, "height": 1080})
    app.page.wait_for_timeout(800)
    app.page.screenshot(path=str(artifacts / "main-1920x1080.png"))
    assert app.errors() == [], app.errors()


def test_omega1_changes_the_peak_and_latency(app, artifacts):
    """Typed values and a real slider drag each change the peak to the core's value for that ω₁;
    rapid moves coalesce. Latency is measured on the page's clock (harness.py) and printed."""
    install_probe(app.page)
    app.open()
    assert app.peak_M_text() == preset_peak("fig1")
    watch_summary(app.page)
    typed = []
    for value in (2.0, 1.5, 0.5, 1.2, 0.8):
        reset_probe(app.page)
        _type_value(app, "omega1_deg_s", value)
        typed.append(probe_result(app.page, omega1_peak(value)))
    # a real drag of the slider handle: release -> updated summary
    handle = app.page.locator(".ws-w-omega1_deg_s .noUi-handle").first
    box = handle.bounding_box()
    y = box["y"] + box["height"] / 2
    app.page.mouse.move(box["x"] + box["width"] / 2, y)
    app.page.mouse.down()
    app.page.mouse.move(box["x"] + 60, y, steps=8)
    reset_probe(app.page)
    app.page.mouse.up()
    app.page.wait_for_function("() => window.__wsProbe.some(e => e[1] === 'summary')", timeout=UPDATE_TIMEOUT_MS)
    shown = float(app.page.locator(".ws-w-omega1_deg_s input").first.input_value())
    assert shown > 0.8
    dragged = probe_result(app.page, omega1_peak(shown))
    # rapid moves coalesce: only the last value's result stays on screen
    for value in (2.2, 2.4, 2.6):
        _type_value(app, "omega1_deg_s", value)
    app.wait_peak_is(omega1_peak(2.6))
    server_ms = float(app.page.locator(".ws-server-ms").first.inner_text())
    ms = lambda key, runs: ", ".join(f"{r[key]:.0f}" for r in runs)  # noqa: E731
    med = lambda key, runs: statistics.median(r[key] for r in runs)  # noqa: E731
    report = (f"\n[latency] Fig. 1, page clock, input event -> summary shown: typed {ms('summary_ms', typed)} ms "
              f"(median {med('summary_ms', typed):.0f}); -> plots and 3D view painted: {ms('painted_ms', typed)} ms "
              f"(median {med('painted_ms', typed):.0f}); slider drag release -> summary {dragged['summary_ms']:.0f} ms, "
              f"painted {dragged['painted_ms']:.0f} ms; server part of the last run {server_ms:.0f} ms")
    print(report)
    (artifacts / "latency.txt").write_text(report.strip() + "\n", encoding="utf-8")
    assert app.errors() == [], app.errors()


def test_fig2_preset_switches_to_retraction(app):
    app.open()
    app.page.locator(".ws-w-preset select").first.select_option(index=1)  # Fig. 2
    app.page.get_by_text("retract → final l = 15 m").first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    live = app.source("live")
    assert live["length"][0] == pytest.approx(150.0) and live["length"][-1] == pytest.approx(15.0)
    assert all(b <= a + 1e-9 for a, b in zip(live["length"], live["length"][1:]))
    assert app.peak_M_text() == preset_peak("fig2")
    assert "preset=fig2" in app.page.url  # the URL follows the scenario
    assert app.errors() == []


def test_player_advances_the_3d_view(app):
    app.open()
    before = app.drawn_boom()
    app.page.locator(".ws-player button.first").first.click()
    start = app.wait_boom_changes(before)
    n0 = int(wispsim.simulate(wispsim.preset("fig1")).n_links[0])
    assert len(start["z"]) == n0 + 2  # t = 0: all particles P1..P_{n+2}
    app.page.locator(".ws-player button.play").first.click()
    after = app.wait_boom_changes(start)
    app.page.wait_for_timeout(1500)
    app.page.locator(".ws-player button.pause").first.click()
    later = app.drawn_boom()
    assert max(later["z"]) > max(start["z"])  # the boom grows as the Player advances
    cursor = app.page.evaluate("() => { const out = []; for (const m of Bokeh.documents[0].all_models) "
                               "if (m.name === 'cursor') out.push(m.location); return out; }")
    assert len(cursor) == 3 and len(set(cursor)) == 1 and cursor[0] > 0  # the shared time cursor moved
    # the view rotates and zooms in the browser: redraws of the same boom, nothing sent to the server
    canvas = app.page.locator(".ws-beam3d-canvas").first
    draws = lambda: int(canvas.get_attribute("data-draws"))  # noqa: E731
    app.page.wait_for_timeout(500)  # a Player step already on its way when paused lands first
    box, before_draws, shown = canvas.bounding_box(), draws(), app.drawn_boom()
    app.page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    app.page.mouse.down()
    app.page.mouse.move(box["x"] + box["width"] / 2 + 80, box["y"] + box["height"] / 2 + 20, steps=5)
    app.page.mouse.up()
    app.page.mouse.wheel(0, -300)
    assert draws() >= before_draws + 5
    assert app.drawn_boom() == shown
    assert after and app.errors() == []


def test_csv_download_equals_wispsim_run(app, tmp_path):
    ref_path = tmp_path / "ref.csv"
    subprocess.run([str(BIN / "wispsim"), "run", "fig1", "--out", str(ref_path)], check=True, capture_output=True)
    app.open()
    with app.page.expect_download(timeout=UPDATE_TIMEOUT_MS) as dl:
        app.page.locator(".ws-dl-csv button, .ws-dl-csv a").first.click()
    got_path = tmp_path / "got.csv"
    dl.value.save_as(got_path)
    ref = list(csv.reader(io.StringIO(ref_path.read_text())))
    got = list(csv.reader(io.StringIO(got_path.read_text())))
    assert got[0] == ref[0] and len(got) == len(ref) > 1000
    # the page's run arrives in windows: the CLI's whole run to round-off (docs/model.md, "Numerical integration")
    for a, b in zip(got[1:], ref[1:]):
        assert all(math.isclose(float(x), float(y), rel_tol=1e-12, abs_tol=1e-12) for x, y in zip(a, b)), (a, b)
    # the scenario JSON download validates and is the Fig. 1 scenario
    with app.page.expect_download(timeout=UPDATE_TIMEOUT_MS) as dl:
        app.page.locator(".ws-dl-json button, .ws-dl-json a").first.click()
    j = tmp_path / "s.json"
    dl.value.save_as(j)
    assert wispsim.Scenario.from_json(j.read_bytes()) == wispsim.preset("fig1")


def test_an_invalid_combination_is_explained_next_to_its_widget(app):
    app.open()
    _type_value(app, "final_length_m", 10.0)  # an extrusion that would end shorter than it starts
    message = app.page.locator(".ws-w-final_length_m .ws-field-error").get_by_text("deployment.final_length_m")
    message.first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    assert app.peak_M_text() == preset_peak("fig1")  # the previous good result stays on screen
    _type_value(app, "final_length_m", 150.0)
    message.first.wait_for(state="hidden", timeout=UPDATE_TIMEOUT_MS)
    assert app.errors() == [], app.errors()  # includes requests that failed (e.g. to a CDN)


def test_a_typed_value_outside_the_fields_range_is_explained_not_dropped(app):
    """A number box passes every value to the validator: Bokeh's spinner with bounds kept its old
    value for a typed 40 deg/s, with no message, the box showing 40 over the result for 1 deg/s."""
    app.open()
    _type_value(app, "omega1_deg_s", 40)
    message = app.page.locator(".ws-w-omega1_deg_s .ws-field-error").get_by_text(
        "ω₁ = 40 deg/s (allowed >= -28.6478 and <= 28.6478 deg/s)")
    message.first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    assert "spin.omega_rad_s[0]" in message.first.inner_text()
    assert app.peak_M_text() == preset_peak("fig1")  # the last good result stays
    _type_value(app, "dt_s", 0)  # below the range, in a field's own units
    app.page.locator(".ws-w-dt_s .ws-field-error").get_by_text(
        "output.dt_s: value 0.0 s is out of range (allowed > 0.001 and <= 10000 s)").first.wait_for(
        timeout=UPDATE_TIMEOUT_MS)
    _type_value(app, "dt_s", 1)
    _type_value(app, "omega1_deg_s", 2)
    assert app.wait_peak_not(preset_peak("fig1")) == omega1_peak(2.0)  # the app kept running
    message.first.wait_for(state="hidden", timeout=UPDATE_TIMEOUT_MS)
    assert app.errors() == [], app.errors()


def test_bad_upload_shows_the_error_and_the_app_keeps_working(app, tmp_path):
    app.open()
    bad = tmp_path / "bad.json"
    bad.write_text('{"deployment": {"v_max_m_s": "fast"}, "spin": {"omega_rad_s": [1, 2]}')
    app.page.locator(".ws-upload input[type=file]").first.set_input_files(str(bad))
    app.page.get_by_text("bad.json was not loaded").first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    assert app.peak_M_text() == preset_peak("fig1")  # previous result kept
    # still works: a later valid change updates the summary
    _type_value(app, "omega1_deg_s", 2.0)
    assert app.wait_peak_not(preset_peak("fig1")) == omega1_peak(2.0)
    # a valid upload loads (Fig. 2 from a file)
    good = tmp_path / "mine.json"
    good.write_text(wispsim.preset("fig2").with_overrides({"name": "mine"}).to_json())
    app.page.locator(".ws-upload input[type=file]").first.set_input_files(str(good))
    app.page.get_by_text("Loaded mine.json").first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    app.page.get_by_text("retract → final l = 15 m").first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    assert [m for m in app.errors() if "bad.json" not in m[1]] == []


def test_url_scenario_round_trip_and_bad_link(app, server):
    scn = wispsim.preset("fig1").with_overrides({"spin.omega_rad_s": [0.03, 0.0, 0.0], "deployment.hold_s": 200.0})
    q = urllib.parse.urlencode({"preset": "fig1", "s": json.dumps({"spin": {"omega_rad_s": [0.03, 0.0, 0.0]},
                                                                    "deployment": {"hold_s": 200.0}})})
    app.open("?" + q)
    want = shown_peak(scn)
    app.wait_peak_is(want)
    app.open("?preset=fig1&s=" + urllib.parse.quote('{"spin": {"omega_rad_s": [9, 0, 0]}}'))
    app.page.get_by_text("The scenario in the link was not loaded").first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    app.wait_peak_is(preset_peak("fig1"))
    assert app.errors() == []


STREAM_RECORDER_JS = """
window.__streamSamples = [];
setInterval(() => {
  if (!window.Bokeh || !Bokeh.documents.length) return;
  let n = null, progress = null;
  for (const m of Bokeh.documents[0].all_models) {
    if (m.name === "live" && m.data !== undefined) {
      const t = m.data instanceof Map ? m.data.get("t") : m.data.t;
      n = t ? t.length : 0;
    }
    if (m.css_classes && m.css_classes.includes("ws-progress")) progress = m.value;
  }
  window.__streamSamples.push([n, progress]);
}, 25);
"""


def test_a_long_run_streams_into_the_plots_with_progress(app):
    """A fine-grained run (L = 0.5 m, 0.1 s output, ν = 8: ~44k outputs, seconds of solving) fills
    the plots window by window while the progress bar advances, and ends with the core's numbers."""
    overrides = {"chain": {"link_length_m": 0.5, "modes": 8}, "output": {"dt_s": 0.1}, "deployment": {"hold_s": 3000.0}}
    ref = wispsim.simulate(wispsim.preset("fig1").with_overrides(
        {"chain.link_length_m": 0.5, "chain.modes": 8, "output.dt_s": 0.1, "deployment.hold_s": 3000.0}))
    app.page.add_init_script(STREAM_RECORDER_JS)
    app.page.goto(app.base_url + "?" + urllib.parse.urlencode({"preset": "fig1", "s": json.dumps(overrides)}))
    app.wait_peak_is(f"{ref.summary['peak_root_moment_Nm']:.4g}")
    samples = app.page.evaluate("() => window.__streamSamples")
    partial = [(n, p) for n, p in samples if n is not None and 0 < n < len(ref.t)]
    assert partial, "the plots never showed a partial run"
    assert any(p is not None and 0 < p < 100 for _, p in partial), "no intermediate progress was shown"
    assert [n for n, _ in partial] == sorted(n for n, _ in partial)  # windows only ever add rows
    assert len(app.source("live")["t"]) == len(ref.t)
    assert app.errors() == []


def test_library_save_and_load(app, browser, server):
    other = AppPage(browser.new_page(), server["url"]).open()  # another engineer's session
    other.page.get_by_text("Library", exact=True).first.click()
    app.open()
    _type_value(app, "omega1_deg_s", 2.0)
    peak2 = app.wait_peak_not(preset_peak("fig1"))
    app.page.get_by_text("Library", exact=True).first.click()
    name = f"browser-test-{time.time():.0f}"
    app.page.locator(".ws-lib-name input").first.fill(name)
    app.page.locator(".ws-lib-name input").first.press("Tab")
    app.page.locator(".ws-lib-save button").first.click()
    app.page.get_by_text(f"Saved “{name}”").first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    row = app.page.locator(".ws-lib-table .tabulator-row", has_text=name).first
    row.wait_for(timeout=UPDATE_TIMEOUT_MS)
    assert peak2.split(".")[0] in row.inner_text()  # peak M listed
    # the other session's list picks the entry up by itself (revision poll, every few seconds)
    other.page.locator(".ws-lib-table .tabulator-row", has_text=name).first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    other.page.close()
    app.page.get_by_text("Single run", exact=True).first.click()
    _type_value(app, "omega1_deg_s", 1.0)
    app.wait_peak_not(peak2)
    app.page.get_by_text("Library", exact=True).first.click()
    row.click()
    app.page.locator(".ws-lib-load button").first.click()
    app.page.get_by_text(f"Loaded “{name}”").first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    app.page.get_by_text("Single run", exact=True).first.click()
    app.wait_peak_is(peak2)
    assert app.errors() == []


LAYOUT_JS = "() => { " + FIND_BY_CLASS_JS + """
  const box = (e) => { const r = e.getBoundingClientRect(); return {left: r.left, right: r.right, top: r.top,
                                                                      bottom: r.bottom}; };
  const all = (root, sel) => [...root.querySelectorAll(sel),
      ...[...root.querySelectorAll('*')].filter(e => e.shadowRoot).flatMap(e => all(e.shadowRoot, sel))];
  const traces = (v) => v.model.type === 'Figure' && v.el.checkVisibility({visibilityProperty: true})
      && /^(Tip deflection|Root bending|Boom outside)/.test(v.model.title.text);
  const ctx = document.createElement('canvas').getContext('2d');
  const titles = [];  // each title's drawn extent against its figure's canvas
  for (const v of Bokeh.index.all_views()) {
    if (v.model.type !== 'Title' || !v.model.text || !traces(v.parent)) continue;
    const m = v.model;
    ctx.font = `${m.text_font_style} ${m.text_font_size} ${m.text_font}`;
    titles.push({text: m.text, right: v.bbox.left + ctx.measureText(m.text).width, canvas: v.parent.bbox.right});
  }
  const plots = [...Bokeh.index.all_views()].filter(traces).map(v => box(v.el));
  const main = document.getElementById('main');
  const player = findByClass(document, 'ws-player');
  return {page: [document.documentElement.scrollWidth, window.innerWidth], main: [main.scrollWidth, main.clientWidth],
          titles, plots, view3d: box(findByClass(document, 'ws-beam3d-canvas')), player: box(player),
          buttons: all(player.shadowRoot, 'button').map(box)};
}"""


def test_layout_reflows_at_820px_and_titles_fit_at_1280px(app):
    """At 1280 px every plot title fits its canvas; at 820 px (half a laptop screen) nothing runs
    past the window: the 3D view goes below the plots and the Player's buttons stay inside it."""
    app.page.set_viewport_size({"width": 1280, "height": 900})
    app.open()
    wide = app.page.evaluate(LAYOUT_JS)
    assert len(wide["plots"]) == 3 and len(wide["titles"]) == 4, wide["titles"]
    for t in wide["titles"]:
        assert t["right"] <= t["canvas"], t  # not cut ("... margin 9")
    assert wide["view3d"]["left"] >= max(p["right"] for p in wide["plots"]) - 1  # side by side at 1280
    app.page.set_viewport_size({"width": 820, "height": 900})
    app.page.wait_for_timeout(1500)  # Bokeh re-lays out on resize
    narrow = app.page.evaluate(LAYOUT_JS)
    assert narrow["page"][0] <= narrow["page"][1], narrow["page"]  # no sideways scroll of the page
    assert narrow["main"][0] <= narrow["main"][1], narrow["main"]  # nor of the main area
    assert narrow["view3d"]["top"] >= max(p["bottom"] for p in narrow["plots"]) - 1  # the 3D view below
    for p in narrow["plots"]:
        assert p["right"] <= 820
    for t in narrow["titles"]:
        assert t["right"] <= t["canvas"], t
    assert narrow["buttons"] and max(b["right"] for b in narrow["buttons"]) <= narrow["player"]["right"] + 0.5
    assert app.errors() == [], app.errors()


def test_report_download_is_one_offline_file_of_what_is_shown(app, browser, tmp_path):
    """The report: the scenario, the summary cards with the core's peaks, the three plots, model and
    version, in one HTML file that renders with no network and no server."""
    app.open()
    with app.page.expect_download(timeout=UPDATE_TIMEOUT_MS) as dl:
        app.page.locator(".ws-dl-report button, .ws-dl-report a").first.click()
    assert dl.value.suggested_filename == "wispsim-fig1-report.html"
    path = tmp_path / "report.html"
    dl.value.save_as(path)
    text = path.read_text(encoding="utf-8")
    ref = wispsim.simulate(wispsim.preset("fig1")).summary
    pre = re.search(r'<pre class="ws-report-scenario">(.*?)</pre>', text, re.S).group(1)
    assert wispsim.Scenario.from_json(html.unescape(pre).encode()) == wispsim.preset("fig1")
    assert f'<span class="ws-peak-M">{ref["peak_root_moment_Nm"]:.4g}</span>' in text
    assert f'<span class="ws-peak-tip">{ref["peak_tip_deflection_m"]:.4g}</span>' in text
    assert f"wispsim {wispsim.__version__}" in text and "paper&#x27;s chain" in text
    # nothing to fetch (Bokeh's inlined code holds a CDN address for MathJax, used only for math text)
    assert not re.findall(r"""<(?:script|link|img|iframe)\b[^>]*(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", text)
    offline = browser.new_page()
    fetched = []

    def only_the_file(route):
        if route.request.url == path.as_uri():
            return route.continue_()
        fetched.append(route.request.url)
        return route.abort()

    offline.route("**/*", only_the_file)
    errors = []
    offline.on("pageerror", lambda e: errors.append(str(e)))
    offline.goto(path.as_uri())
    figures = "[...Bokeh.index.all_views()].filter(v => v.model.type === 'Figure')"
    offline.wait_for_function(f"() => window.Bokeh && Bokeh.index && {figures}.length === 3", timeout=UPDATE_TIMEOUT_MS)
    titles = offline.evaluate(f"() => {figures}.map(v => v.model.title.text)")
    assert sorted(titles) == ["Boom outside length l (m)", "Root bending moment M (N·m)",
                              "Tip deflection x₁, y₁ (m)"]
    assert fetched == [] and errors == []
    offline.close()


def test_the_continuous_beam_as_a_model_and_as_an_overlay(app):
    """A chain run says how far it is from the continuous beam; choosing the beam shows the core's
    continuum numbers with the link length unused; the overlay draws the beam's curves."""
    beam_scn = wispsim.preset("fig1").with_overrides({"model": "continuum"})
    beam = wispsim.simulate(beam_scn).summary
    chain = wispsim.simulate(wispsim.preset("fig1")).summary
    app.open()
    pct = 100 * chain["discretization_error"]["root_moment"]
    want = f"chain L = 5 m: +{pct:.0f} % over the continuous beam ({beam['peak_root_moment_Nm']:.4g} N·m)"
    assert app.page.get_by_text(want).count() == 1
    app.page.locator(".ws-w-model select").first.select_option(label="continuous beam (docs/model.md)")
    app.wait_peak_is(f"{beam['peak_root_moment_Nm']:.4g}")
    assert app.text(".ws-peak-tip") == f"{beam['peak_tip_deflection_m']:.4g}"
    assert app.text(".ws-model") == "continuous beam"
    assert app.page.locator(".ws-disc").count() == 0
    assert app.page.locator(".ws-w-link_length_m input").first.is_disabled()
    assert len(app.source("live")["t"]) == len(wispsim.simulate(beam_scn).t)
    app.page.locator(".ws-w-model select").first.select_option(label="paper's chain (Eqs. 8–32)")
    app.wait_peak_is(preset_peak("fig1"))
    app.page.locator(".ws-overlay-beam input").first.check()
    app.page.wait_for_function("() => { for (const m of Bokeh.documents[0].all_models) if (m.name === 'beam') "
                               "{ const t = m.data instanceof Map ? m.data.get('t') : m.data.t; return t.length > 0; }"
                               " return false; }", timeout=UPDATE_TIMEOUT_MS)
    assert max(app.source("beam")["M"]) == pytest.approx(beam["peak_root_moment_Nm"], rel=1e-12)
    assert app.errors() == [], app.errors()


def test_sweep_points_outside_the_cap_are_refused_by_name_in_the_page(app):
    """Typed 100 points (cap 50) was kept at 8 by the bounded spinner and the 8 x 8 grid ran."""
    app.open()
    app.page.get_by_text("Sweep", exact=True).first.click()
    points = app.page.locator(".bk-input-group:has-text('points') input")
    points.first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    points.nth(0).fill("100")
    points.nth(0).press("Enter")
    app.page.get_by_role("button", name="Run sweep").first.click()
    app.page.get_by_text("Cannot run: x axis points: value 100 is out of range (allowed 1..50)").first.wait_for(
        timeout=UPDATE_TIMEOUT_MS)
    assert app.source("sweep_cells")["row"] == []  # nothing ran
    points.nth(0).fill("2")
    points.nth(0).press("Enter")
    points.nth(1).fill("2")
    points.nth(1).press("Enter")
    app.page.get_by_role("button", name="Run sweep").first.click()
    app.page.get_by_text("4 / 4 scenarios in").first.wait_for(timeout=UPDATE_TIMEOUT_MS)
    assert app.errors() == [], app.errors()
