"""What the browser tests and `benchmarks/bench_dashboard.py` share: a `panel serve app` process and
an in-page latency probe.

The probe measures on the page's own clock (``performance.now()``), from the user's input event
(Enter in a number box, or the release of a slider handle) to
  * ``summary_ms``: the summary card's peak-M text changing in the DOM (a MutationObserver), and
  * ``painted_ms``: the second animation frame after the last websocket message that changed data
    or text in the page (plots, summary, 3D view), i.e. a frame after the browser drew them.
Measuring through Playwright instead (``wait_for_function`` polling from the test process) adds
the polling and round trips, and stalls whenever the page's main thread is busy.
"""

from __future__ import annotations

import functools
import math
import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import wispsim
from process_group import stop_group

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"  # Debian's; Playwright cannot download its own browser here
CHROMIUM_ARGS = ["--no-sandbox", "--disable-dev-shm-usage", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]

PROBE_INIT_JS = r"""
(() => {
  window.__wsProbe = [];
  const log = (...e) => window.__wsProbe.push([performance.now(), ...e]);
  const CONTENT = /ColumnDataChanged|ColumnsStreamed|"attr":"(text|frame|scene|object)"/;
  const Native = window.WebSocket;
  class Probed extends Native {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", (ev) => {
        if (typeof ev.data === "string" && CONTENT.test(ev.data))
          requestAnimationFrame(() => requestAnimationFrame(() => log("painted")));
      });
    }
  }
  window.WebSocket = Probed;
  document.addEventListener("keydown", (e) => { if (e.key === "Enter") log("input"); }, true);
  document.addEventListener("pointerup", () => log("input"), true);
})();
"""

# Panel renders components in shadow DOM: document.querySelector does not see into them.
FIND_BY_CLASS_JS = """function findByClass(root, cls) {
  for (const e of root.querySelectorAll('*')) {
    if (e.classList && e.classList.contains(cls)) return e;
    if (e.shadowRoot) { const r = findByClass(e.shadowRoot, cls); if (r) return r; } }
  return null; }"""

# the peak root moment shown in the summary card (4 significant digits), or null
PEAK_JS = ("() => { " + FIND_BY_CLASS_JS +
           " const e = findByClass(document, 'ws-peak-M'); return e ? e.textContent : null; }")

WATCH_SUMMARY_JS = "() => { " + FIND_BY_CLASS_JS + """
  const el = findByClass(document, 'ws-peak-M');
  if (!el) return false;
  new MutationObserver(() => { const now = findByClass(document, 'ws-peak-M');
      window.__wsProbe.push([performance.now(), "summary", now ? now.textContent : null]); })
    .observe(el.getRootNode(), {subtree: true, childList: true, characterData: true});
  return true;
}"""


def shown_peak(scenario) -> str:
    """The summary card's peak root moment for ``scenario``, computed by the core."""
    return f"{wispsim.simulate(scenario).summary['peak_root_moment_Nm']:.4g}"


@functools.lru_cache(maxsize=None)
def preset_peak(name: str) -> str:
    return shown_peak(wispsim.preset(name))


def omega1_peak(omega1_deg_s: float, preset: str = "fig1") -> str:
    """The same for ``preset`` with ω = (ω₁, 0, 0), ω₁ in deg/s as typed in the dashboard."""
    return shown_peak(wispsim.preset(preset).with_overrides(
        {"spin.omega_rad_s": [math.radians(omega1_deg_s), 0.0, 0.0]}))


def install_probe(page):
    """Call before the page is opened."""
    page.add_init_script(PROBE_INIT_JS)


def watch_summary(page):
    """Call once the summary card is on the page."""
    if not page.evaluate(WATCH_SUMMARY_JS):
        raise AssertionError("the summary card (.ws-peak-M) is not on the page")


def reset_probe(page):
    page.evaluate("() => { window.__wsProbe = []; }")


def probe_result(page, want_text: str | None, quiet_ms: int = 600, timeout_ms: int = 90_000) -> dict:
    """After an input: wait until the summary shows ``want_text`` (None: until something was
    painted) and no paint followed for ``quiet_ms``; return the times from the last input event."""
    page.wait_for_function(
        """([want, quiet]) => { const log = window.__wsProbe; const now = performance.now();
             const paints = log.filter(e => e[1] === 'painted');
             const shown = want === null ? paints.length > 0 : log.some(e => e[1] === 'summary' && e[2] === want);
             const last = paints.length ? paints[paints.length - 1][0] : 0;
             return shown && now - last > quiet; }""",
        arg=[want_text, quiet_ms], timeout=timeout_ms, polling=100)
    log = page.evaluate("() => window.__wsProbe")
    inputs = [e[0] for e in log if e[1] == "input"]
    if not inputs:
        raise AssertionError("no input event was recorded")
    t0 = inputs[-1]
    paints = [e[0] for e in log if e[1] == "painted" and e[0] >= t0]
    if want_text is None:
        return {"painted_ms": paints[-1] - t0}
    shown = [e[0] for e in log if e[1] == "summary" and e[2] == want_text and e[0] >= t0]
    return {"summary_ms": shown[0] - t0, "painted_ms": (paints[-1] if paints else shown[0]) - t0}


def start_server(port: int, log_path: Path, env_extra: dict | None = None) -> subprocess.Popen:
    """`panel serve app` on 127.0.0.1:port in its own process group (stop it with ``process_group.stop_group``)."""
    panel = Path(sys.executable).parent / "panel"
    env = {**os.environ, "BOKEH_RESOURCES": "server", **(env_extra or {})}
    log = open(log_path, "w")
    proc = subprocess.Popen(
        [str(panel), "serve", "app", "--address", "127.0.0.1", "--port", str(port),
         "--allow-websocket-origin", f"127.0.0.1:{port}", "--liveness"],
        cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    log.close()
    return proc


def wait_live(proc: subprocess.Popen, port: int, log_path: Path, timeout_s: float) -> None:
    deadline = time.time() + timeout_s
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"panel serve exited with {proc.returncode}:\n{log_path.read_text()}")
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/liveness", timeout=2):
                return
        except OSError:
            if time.time() > deadline:
                stop_group(proc)
                raise RuntimeError(f"panel serve did not start in {timeout_s:.0f} s:\n{log_path.read_text()}")
            time.sleep(0.3)

