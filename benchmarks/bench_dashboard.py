"""End-to-end dashboard latency in headless Chromium, measured on the page's clock.

    python benchmarks/bench_dashboard.py [--moves 9] [--write-docs]

Starts `panel serve app` (tests/browser/harness.py, the same harness as the browser tests), opens
the page and measures, from the user's input event:
  * a typed value of ω₁ (Enter) -> the summary shows the new peak, and -> plots and 3D view painted;
  * a slider drag released -> the same two;
  * a preset chosen (every widget changes at once) -> the same two;
  * one Player step -> the 3D view redrawn;
  * typed values while a second browser session runs the nonlinear check (seconds of CPU in a
    worker thread), which shows whether computations block other sessions.
Each new value is checked against ``wispsim.simulate`` for that ω₁ before its time counts.
``--write-docs`` writes docs/dashboard-latency.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "browser"))

from harness import (CHROMIUM, CHROMIUM_ARGS, PEAK_JS, install_probe, omega1_peak, preset_peak,  # noqa: E402
                     probe_result, reset_probe, start_server, stop_server, wait_live, watch_summary)

def open_page(browser, url, probe=True):
    page = browser.new_page(viewport={"width": 1366, "height": 768})
    if probe:
        install_probe(page)
    t0 = time.perf_counter()
    page.goto(url)
    page.wait_for_function(f"() => ({PEAK_JS})() !== null", timeout=120_000)
    page.wait_for_function("() => window.Bokeh && Bokeh.documents.length > 0 && Bokeh.documents[0].is_idle !== false",
                           timeout=120_000)
    opened = time.perf_counter() - t0
    if probe:
        watch_summary(page)
    return page, opened


def type_omega1(page, value):
    box = page.locator(".ws-w-omega1_deg_s input").first
    box.fill(str(value))
    reset_probe(page)
    box.press("Enter")
    out = probe_result(page, omega1_peak(value))
    out["server_ms"] = float(page.locator(".ws-server-ms").first.inner_text())
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--moves", type=int, default=9, help="typed values per measurement")
    ap.add_argument("--write-docs", action="store_true")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tmp = Path(tempfile.mkdtemp(prefix="wispsim-bench-"))
    proc = start_server(port, tmp / "panel.log", {"WISPSIM_LIBRARY": str(tmp / "library.sqlite3")})
    values = [round(0.3 + 0.25 * i, 2) for i in range(args.moves)]
    report = {}
    try:
        wait_live(proc, port, tmp / "panel.log", 120)
        url = f"http://127.0.0.1:{port}/app"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page, report["page_open_s"] = open_page(browser, url)
            report["typed"] = [type_omega1(page, v) for v in values]

            handle = page.locator(".ws-w-omega1_deg_s .noUi-handle").first
            box = handle.bounding_box()
            y = box["y"] + box["height"] / 2
            page.mouse.move(box["x"] + box["width"] / 2, y)
            page.mouse.down()
            page.mouse.move(box["x"] - 40, y, steps=8)
            reset_probe(page)
            page.mouse.up()
            page.wait_for_function("() => window.__wsProbe.some(e => e[1] === 'summary')", timeout=90_000)
            shown = float(page.locator(".ws-w-omega1_deg_s input").first.input_value())
            report["drag"] = probe_result(page, omega1_peak(shown))

            presets = []
            for index, name in ((1, "fig2"), (3, "fig5"), (4, "fig6"), (0, "fig1")):
                reset_probe(page)
                page.evaluate("() => window.__wsProbe.push([performance.now(), 'input'])")  # a select's change
                page.locator(".ws-w-preset select").first.select_option(index=index)  # event is not composed
                presets.append(probe_result(page, preset_peak(name)))
            report["preset"] = presets

            steps = []
            for _ in range(5):
                reset_probe(page)
                page.locator(".ws-player button.next").first.click()
                steps.append(probe_result(page, None, quiet_ms=300))
            report["player_step"] = steps

            other, _ = open_page(browser, url, probe=False)
            other.locator(".ws-nl button").first.click()
            page.wait_for_timeout(300)
            done = other.get_by_text("nonlinear: peak M")
            busy = []
            for v in values:
                if done.count():
                    break
                busy.append(type_omega1(page, v + 0.05))
                busy[-1]["other_still_computing"] = not done.count()
            report["typed_while_other_session_computes"] = [r for r in busy if r["other_still_computing"]]
            done.first.wait_for(timeout=120_000)
            browser.close()
    finally:
        stop_server(proc)
    report["load_average"] = os.getloadavg()[0]
    print_report(report)
    if args.write_docs:
        write_docs(report)


def _stats(runs, key):
    xs = [r[key] for r in runs]
    return f"median {statistics.median(xs):.0f} ms (min {min(xs):.0f}, max {max(xs):.0f}, n = {len(xs)})"


def rows(report):
    t, b = report["typed"], report["typed_while_other_session_computes"]
    return [
        ("page open (navigation -> Fig. 1 computed and drawn)", f"{report['page_open_s']:.1f} s"),
        ("typed ω₁ -> summary shows the new peak", _stats(t, "summary_ms")),
        ("typed ω₁ -> plots and 3D view painted", _stats(t, "painted_ms")),
        ("  of which on the server (validate, solve, build the update)", _stats(t, "server_ms")),
        ("slider drag released -> summary / painted",
         f"{report['drag']['summary_ms']:.0f} ms / {report['drag']['painted_ms']:.0f} ms"),
        ("preset chosen (Figs. 2, 5, 6, 1) -> summary", _stats(report["preset"], "summary_ms")),
        ("preset chosen -> painted", _stats(report["preset"], "painted_ms")),
        ("Player step -> 3D view redrawn", _stats(report["player_step"], "painted_ms")),
    ] + ([("typed ω₁ while another session runs the nonlinear check -> summary", _stats(b, "summary_ms")),
          ("the same -> painted", _stats(b, "painted_ms"))] if b else
         [("typed ω₁ while another session runs the nonlinear check", "not measured: the check ended first")])


def print_report(report):
    for name, value in rows(report):
        print(f"{name:72s} {value}")
    print(f"load average {report['load_average']:.1f} on {os.cpu_count()} cores")


def write_docs(report):
    lines = ["# Dashboard latency", "",
             "Generated by `python benchmarks/bench_dashboard.py --write-docs`: a real `panel serve app` and "
             "Debian's headless Chromium on the same machine "
             f"({platform.machine()}, {os.cpu_count()} cores, load average {report['load_average']:.1f} at the end). "
             "Times are on the page's clock, from the input event to the summary's DOM change and to the "
             "second animation frame after the last message that changed the page (harness.py). "
             "Every new value was checked against `wispsim.simulate` first. The case is Fig. 1 "
             "(1992 outputs, 26 stage switches).", "",
             "| measurement | result |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows(report)]
    lines += ["", "Where the time goes: the server's part is in the table; the rest is the websocket messages and "
              "the browser drawing the summary, the three Bokeh plots and the 3D view. The 3D view is a 2D-canvas drawing (app/beam3d.js): "
              "with plotly's WebGL scene, software rendering on a machine without a GPU cost ~1.3 s of the "
              "page's main thread per update and ~7 s at page open."]
    (ROOT / "docs" / "dashboard-latency.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
