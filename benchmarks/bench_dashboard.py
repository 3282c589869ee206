"""End-to-end dashboard latency in headless Chromium, measured on the page's clock.

    python benchmarks/bench_dashboard.py [--moves 9] [--opens 5] [--open-only] [--write-docs]

Starts `panel serve app` (tests/browser/harness.py, the same harness as the browser tests) and, for
reference, `panel serve benchmarks/minimal_app.py` (one slider, one 2,000-point Bokeh line), and
measures page opens in the same run, alternating the two apps: navigation -> the page drawn (the
Bokeh document idle; for the dashboard also Fig. 1's summary and the 3D view's boom), on the page's
clock. Meanwhile a separate process asks each server for `/liveness` every 50 ms: the longest answer
is how long any other user's request waits while a page opens (also reported: their p95, how many
took over 0.3 s, and the longest during the first page open after the server started). A second round of dashboard opens
runs while two other sessions (bokeh.client) change ω₁ every second.

Then it opens the dashboard once more and measures, from the user's input event:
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
import json
import os
import platform
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests" / "browser"), str(ROOT / "tests")]

from harness import (CHROMIUM, CHROMIUM_ARGS, FIND_BY_CLASS_JS, install_probe, omega1_peak,  # noqa: E402
                     preset_peak, probe_result, reset_probe, start_server, wait_live, watch_summary)
from process_group import stop_group  # noqa: E402

import load_test as lt  # noqa: E402  (this script's folder, benchmarks/)

# true once the page is drawn; records the page-clock time of that first true
OPENED_JS = "(dashboard) => { if (window.__wsOpened) return true; " + FIND_BY_CLASS_JS + """
  if (!(window.Bokeh && Bokeh.documents.length > 0 && Bokeh.documents[0].is_idle)) return false;
  if (dashboard) {
    const peak = findByClass(document, 'ws-peak-M'), canvas = findByClass(document, 'ws-beam3d-canvas');
    if (!peak || !canvas || !canvas.__boom) return false;
  }
  window.__wsOpened = performance.now();
  return true; }"""


def open_page(browser, url, probe=True, dashboard=True):
    """A new page at ``url``; returns it and navigation -> drawn in seconds (page clock)."""
    page = browser.new_page(viewport={"width": 1366, "height": 768})
    page.on("pageerror", lambda e: print(f"page error at {url}: {e}", file=sys.stderr))
    page.on("console", lambda m: m.type == "error" and print(f"console error at {url}: {m.text}", file=sys.stderr))
    if probe:
        install_probe(page)
    page.goto(url)
    page.wait_for_function(OPENED_JS, arg=dashboard, timeout=120_000, polling="raf")
    opened = page.evaluate("() => window.__wsOpened") / 1000
    page.wait_for_function("() => window.Bokeh && Bokeh.documents.length > 0 && Bokeh.documents[0].is_idle !== false",
                           timeout=120_000)
    if probe:
        watch_summary(page)
    return page, opened


LIVENESS_PROBE = r"""
import json, sys, time, urllib.request
url, stop = sys.argv[1], sys.argv[2]
import os
out = []
while not os.path.exists(stop):
    t0 = time.perf_counter()
    try:
        urllib.request.urlopen(url, timeout=30).read()
        ok = True
    except OSError:
        ok = False
    out.append([time.time(), time.perf_counter() - t0, ok])
    time.sleep(0.05)
print(json.dumps(out))
"""


class LivenessProbe:
    """`/liveness` every 50 ms from its own process (the benchmark's threads do not slow it)."""

    def __init__(self, port, tmp: Path, name: str):
        self.stop_file = tmp / f"stop-{name}"
        self.proc = subprocess.Popen([sys.executable, "-c", LIVENESS_PROBE, f"http://127.0.0.1:{port}/liveness",
                                      str(self.stop_file)], stdout=subprocess.PIPE, text=True)
        self.windows: dict[str, list[tuple[float, float]]] = {}

    def during(self, key="opens"):
        """Context manager marking a page open: only answers overlapping these windows count."""
        windows = self.windows.setdefault(key, [])

        class _W:
            def __enter__(self):
                self.t0 = time.time()

            def __exit__(self, *exc):
                windows.append((self.t0, time.time()))

        return _W()

    def finish(self) -> dict:
        """Per key of ``during``: the longest answer, how many, their p95, how many over 0.3 s."""
        self.stop_file.touch()
        rows = json.loads(self.proc.communicate(timeout=60)[0] or "[]")
        out = {}
        for key, windows in self.windows.items():
            inside = [d for t, d, ok in rows if any(a - 0.05 <= t + d and t <= b for a, b in windows)]
            out[key] = {"max_s": max(inside, default=float("nan")), "n": len(inside),
                        "over_s": sum(d > 0.3 for d in inside),
                        "failed": sum(1 for _, _, ok in rows if not ok),
                        "p95_s": statistics.quantiles(inside, n=20)[-1] if len(inside) >= 20 else float("nan")}
        return out


def start_minimal_server(port: int, log_path: Path) -> subprocess.Popen:
    panel = Path(sys.executable).parent / "panel"
    with open(log_path, "w") as log:
        return subprocess.Popen(
            [str(panel), "serve", "benchmarks/minimal_app.py", "--address", "127.0.0.1", "--port", str(port),
             "--allow-websocket-origin", f"127.0.0.1:{port}", "--liveness"],
            cwd=ROOT, env={**os.environ, "BOKEH_RESOURCES": "server"}, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True)


def measure_opens(browser, url, minimal_url, port, minimal_port, tmp, opens) -> dict:
    """Page opens of the minimal app and the dashboard, alternating; /liveness during them; then
    dashboard opens while two other sessions update."""
    probes = {"dashboard": LivenessProbe(port, tmp, "dashboard"), "minimal": LivenessProbe(minimal_port, tmp, "minimal")}
    times = {"dashboard": [], "minimal": []}
    try:
        for name, u in (("minimal", minimal_url), ("dashboard", url)):  # warm-up: browser cache
            with probes[name].during("first"):
                open_page(browser, u, probe=False, dashboard=name == "dashboard")[0].close()
        for _ in range(opens):
            for name, u in (("minimal", minimal_url), ("dashboard", url)):
                with probes[name].during():
                    page, s = open_page(browser, u, probe=False, dashboard=name == "dashboard")
                times[name].append(s)
                page.close()
    finally:
        live = {k: p.finish() for k, p in probes.items()}
    out = {"open_s": times, "liveness": {k: v["opens"] for k, v in live.items()},
           "liveness_first": {k: v["first"] for k, v in live.items()}, "load_during_opens": os.getloadavg()[0]}

    lt.import_panel_models()
    lt.import_app_models(ROOT / "app")
    lt.drop_patches_before_pull()
    stats = [lt.SessionStats(i) for i in range(2)]
    drivers = [lt.SessionDriver(st, url, max_updates=1000, update_timeout=60, think_s=1.0) for st in stats]
    for d in drivers:
        d.thread.start()
    for d in drivers:
        d.opened.wait(120)
    busy = LivenessProbe(port, tmp, "busy")
    busy_times = []
    try:
        for d in drivers:
            d.go(time.monotonic() + 3600)
        time.sleep(2.0)
        for _ in range(opens):
            with busy.during():
                page, s = open_page(browser, url, probe=False)
            busy_times.append(s)
            page.close()
    finally:
        out["liveness_busy"] = busy.finish()["opens"]
        for d in drivers:
            d.close()
        for d in drivers:
            d.thread.join(30)
    out["open_busy_s"] = busy_times
    out["busy_updates"] = [x for st in stats for x in st.latencies]
    out["busy_errors"] = [e for st in stats for e in st.errors]
    return out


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
    ap.add_argument("--opens", type=int, default=5, help="page opens of each app")
    ap.add_argument("--open-only", action="store_true", help="only the page opens and /liveness")
    ap.add_argument("--json", type=Path, help="write the report as JSON here")
    ap.add_argument("--write-docs", action="store_true")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    def free_port():
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    port, minimal_port = free_port(), free_port()
    tmp = Path(tempfile.mkdtemp(prefix="wispsim-bench-"))
    proc = start_server(port, tmp / "panel.log", {"WISPSIM_LIBRARY": str(tmp / "library.sqlite3")})
    minimal = start_minimal_server(minimal_port, tmp / "minimal.log")
    values = [round(0.3 + 0.25 * i, 2) for i in range(args.moves)]
    report = {"load_average_start": os.getloadavg()[0]}
    try:
        wait_live(proc, port, tmp / "panel.log", 120)
        wait_live(minimal, minimal_port, tmp / "minimal.log", 120)
        url = f"http://127.0.0.1:{port}/app"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            report.update(measure_opens(browser, url, f"http://127.0.0.1:{minimal_port}/minimal_app", port,
                                        minimal_port, tmp, args.opens))
            if args.open_only:
                browser.close()
                return finish(report, args)
            page, _ = open_page(browser, url)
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
        stop_group(proc)
        stop_group(minimal)
    return finish(report, args)


def finish(report, args):
    report["load_average"] = os.getloadavg()[0]
    print_report(report)
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
    if args.write_docs:
        write_docs(report)


def _med(xs, unit="s"):
    return f"median {statistics.median(xs):.2f} {unit} (min {min(xs):.2f}, max {max(xs):.2f}, n = {len(xs)})"


def open_rows(report):
    d, m = report["open_s"]["dashboard"], report["open_s"]["minimal"]
    lv, lb, lf = report["liveness"], report["liveness_busy"], report["liveness_first"]
    ratio = statistics.median(d) / statistics.median(m)
    return [
        ("page open, minimal Panel app (one slider, one 2,000-point line): navigation -> drawn", _med(m)),
        ("page open, dashboard (navigation -> Fig. 1 computed and drawn, 3D view included)", _med(d)),
        ("dashboard / minimal app, medians", f"{ratio:.2f}×"),
        ("longest `/liveness` answer while a dashboard page opens", _live(lv["dashboard"])),
        ("the same while a minimal-app page opens (its own server)", _live(lv["minimal"])),
        ("the same during the first page open after each server started (dashboard / minimal app)",
         f"{1000 * lf['dashboard']['max_s']:.0f} ms / {1000 * lf['minimal']['max_s']:.0f} ms"),
        ("dashboard page open while two other sessions change ω₁ every second", _med(report["open_busy_s"])),
        ("longest `/liveness` answer then",
         f"{_live(lb)[:-1]}; the other sessions' updates: "
         + (f"median {1000 * statistics.median(report['busy_updates']):.0f} ms, "
            f"max {1000 * max(report['busy_updates']):.0f} ms, n = {len(report['busy_updates'])})"
            if report["busy_updates"] else "none)")),
    ]


def _live(probe):
    over = probe["over_s"]
    return (f"{1000 * probe['max_s']:.0f} ms ({probe['n']} requests, p95 {1000 * probe['p95_s']:.0f} ms, "
            f"{over} over 300 ms)")


def _stats(runs, key):
    xs = [r[key] for r in runs]
    return f"median {statistics.median(xs):.0f} ms (min {min(xs):.0f}, max {max(xs):.0f}, n = {len(xs)})"


def rows(report):
    if "typed" not in report:
        return open_rows(report)
    t, b = report["typed"], report["typed_while_other_session_computes"]
    return open_rows(report) + [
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
    print(f"load average {report['load_average_start']:.1f} at the start, {report['load_during_opens']:.1f} "
          f"after the page opens, {report['load_average']:.1f} at the end, on {os.cpu_count()} cores")


def write_docs(report):
    lines = ["# Dashboard latency", "",
             "Generated by `python benchmarks/bench_dashboard.py --write-docs`: a real `panel serve app` and "
             "Debian's headless Chromium on the same machine "
             f"({platform.machine()}, {os.cpu_count()} cores; load average {report['load_average_start']:.1f} at the "
             f"start, {report['load_during_opens']:.1f} after the page opens, {report['load_average']:.1f} at the end: "
             "the machine is shared, so compare the rows of one run, not runs). "
             "Page opens alternate between the dashboard and a minimal Panel app "
             "(`benchmarks/minimal_app.py`: one slider, one 2,000-point Bokeh line) in the same run, each in a new "
             "page after one warm-up open, and end when the page is drawn (Bokeh's document idle; for the "
             "dashboard also Fig. 1's summary and the 3D view's boom). `/liveness` is asked every 50 ms by a "
             "separate process: its longest answer is how long any other user's request waited. "
             "Other times are on the page's clock, from the input event to the summary's DOM change and to the "
             "second animation frame after the last message that changed the page (harness.py). "
             "Every new value was checked against `wispsim.simulate` first. The case is Fig. 1 "
             "(1992 outputs, 26 stage switches).", "",
             "| measurement | result |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows(report)]
    lines += ["", "How the page open was made shorter (app/main.py, app/state.py, app/views.py, app/heap.py, "
              "app/panel_patches.py): the Library and "
              "Sweep tabs are built the first time they are shown; a paper preset as shipped is solved once per "
              "server process and then answered from memory (the solver is deterministic); the plot lines carry "
              "no selection and mute glyph copies (nothing is selected or muted), and the overlay lines (pins, "
              "the nonlinear check, the continuous beam) are made when first drawn; the page does not load MathJax "
              "(1.8 MB of script; Panel adds it for any HTML pane, and these never typeset maths). Bokeh 3.9.2 "
              "worked out the default of every property of a model it serialized and then dropped it: the "
              "browser's pull of a page took 86 ms of CPU, now 15 ms for the same message, and Bokeh's "
              "callback-signature diagnostics are off (app/panel_patches.py). Panel 1.9.4 dropped the changes "
              "made between the browser's pull and its rendered report, so parts built then never arrived: a "
              "session now counts as connected from the pull (app/panel_patches.py). The 3D view is a "
              "ReactiveHTML component, whose script the browser compiles as it renders the view: as a "
              "JSComponent, its module came through es-module-shims, two imports in a row, each waiting behind "
              "the rest of the page's build, and the 3D view was drawn 0.3-0.9 s after the plots, the last "
              "thing of a page open (traced in Chromium's performance timeline; alternating with that code in "
              "one run, load 5.7-7.4: page open 3.70 s against 5.53 s, 1.75x against 2.62x the minimal app).",
              "", "How other sessions are kept answered while a page opens (the `/liveness` rows): Bokeh builds "
              "a session's models on the server's event loop, and nothing else is answered meanwhile. The page "
              "request now builds only the template; the page's contents are built in parts (the first with the "
              "preset, the Spin card, the tabs and the summary, then the plots, then the 3D view, which the "
              "browser pulls and draws; once Panel's onload reports the page drawn, the Deployment and Model "
              "cards five fields at a time, the compare buttons, the Limits and Files cards and the collapsed "
              "Advanced card, each after the runs of the server's sessions under way, 1 s at most, and after "
              "its own session's, 5 s at most; each takes the builder thread before its session's document, "
              "so that the session's messages do not wait behind other pages' parts, and the parts of a page "
              "being opened go ahead of the parts below the fold), and each "
              "part is made in the builder thread while the loop answers everyone else: the thread holds the "
              "session's document lock and its events, which the loop sends once the part is made ("
              "app/offloop.py); the session's own runs wait for the part under way (`AppState.ready`). The "
              "runs solve in worker processes (app/solver_pool.py): in the server's threads the solver shared "
              "the interpreter lock with every session's updates. The "
              "Library and Sweep "
              "tabs are built the same way when first shown. Made on the loop, the parts held it for up to 150 ms "
              "of CPU each and the page request for up to 200 ms (each callback timed), 150-330 ms of wall time "
              "on this machine at load 3-5; the page request, the template only, now takes 65-90 ms. The first "
              "page of a fresh server no longer imports the dashboard's modules and solves its preset on the "
              "loop (about a second): the server does that when it starts (app/app_hooks.py). A full garbage "
              "collection holds the loop too: the imported modules and each session's page once built are frozen "
              "out of the collector, and what closed sessions leave is collected when no session is left or "
              "every 20 closed, at a moment when no page is being built and no run is under way (5 s at most; "
              "app/heap.py); Panel's extra collection after closed sessions is not run. The minimal app's own "
              "server also answers `/liveness` late while its page opens on a loaded machine: there the page "
              "request builds the whole page on the loop (95-170 ms of CPU), and Chromium, on the same two cores, "
              "takes most of them while a page loads. Measured alternating with the code before these changes "
              "(`--open-only`, two runs of each, load average 4.9-6.7): the longest `/liveness` answer while a "
              "dashboard page opens was 430 and 420 ms before, 130 and 202 ms after; with two other sessions "
              "busy, 423 and 460 ms before, 143 and 164 ms after.",
              "", "Where the time of an update goes: the server's part is in the table; the rest is the websocket "
              "messages and the browser drawing the summary, the three Bokeh plots and the 3D view. The 3D view is "
              "a 2D-canvas drawing (app/beam3d.js): with plotly's WebGL scene, software rendering on a machine "
              "without a GPU cost ~1.3 s of the page's main thread per update and ~7 s at page open."]
    (ROOT / "docs" / "dashboard-latency.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
