"""Browser tests: a real `panel serve app` subprocess, driven by Playwright on Debian's Chromium.

Run in their own pytest process: `.venv/bin/pytest -m browser tests/browser` (Playwright's sync
API and asyncio tests do not mix in one process). Without /usr/bin/chromium the tests are
skipped with the reason, unless WISPSIM_REQUIRE_BROWSER=1, in which case they fail.
"""

from __future__ import annotations

import os
import socket
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from harness import CHROMIUM, CHROMIUM_ARGS, FIND_BY_CLASS_JS, PEAK_JS, ROOT, start_server, wait_live  # noqa: E402
from process_group import stop_group  # noqa: E402

ARTIFACTS = ROOT / "test-artifacts"
SERVER_START_TIMEOUT_S = 90


def _require_chromium():
    if os.path.exists(CHROMIUM) and os.access(CHROMIUM, os.X_OK):
        return
    reason = f"{CHROMIUM} not found: install Debian's chromium (apt-get install -y chromium) to run the browser tests"
    if os.environ.get("WISPSIM_REQUIRE_BROWSER") == "1":
        pytest.fail(reason + " (WISPSIM_REQUIRE_BROWSER=1)", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def browser_type_launch_args(browser_type_launch_args):
    _require_chromium()
    return {
        **browser_type_launch_args,
        "executable_path": CHROMIUM,
        "args": CHROMIUM_ARGS,
    }


@pytest.fixture(scope="session")
def browser_context_args(browser_context_args):
    return {**browser_context_args, "viewport": {"width": 1366, "height": 768}, "accept_downloads": True}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    """`panel serve app` on a free port, in its own process group; the group is killed at the end."""
    _require_chromium()
    port = _free_port()
    log_path = tmp_path_factory.mktemp("server") / "panel.log"
    proc = start_server(port, log_path, {"WISPSIM_LIBRARY": str(log_path.parent / "library.sqlite3")})
    try:
        wait_live(proc, port, log_path, SERVER_START_TIMEOUT_S)
    except RuntimeError as exc:
        pytest.fail(str(exc))
    yield {"url": f"http://127.0.0.1:{port}/app", "port": port, "log": log_path, "proc": proc}
    stop_group(proc)


@pytest.fixture(scope="session")
def artifacts():
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


class AppPage:
    """A loaded dashboard page plus what the browser reported while it ran."""

    def __init__(self, page, base_url):
        self.page = page
        self.base_url = base_url
        self.console = []
        self.requests = []
        page.on("console", lambda m: self.console.append((m.type, m.text)))
        page.on("pageerror", lambda e: self.console.append(("pageerror", str(e))))
        page.on("request", lambda r: self.requests.append(r.url))
        page.on("requestfailed", lambda r: self.console.append(("error", f"request failed: {r.url} ({r.failure})")))

    def open(self, query: str = "", timeout_ms: int = 90000):
        with self.page.expect_console_message(lambda m: "Websocket connection 0 is now open" in m.text,
                                              timeout=timeout_ms):
            self.page.goto(self.base_url + query)
        self.page.wait_for_function(f"() => ({PEAK_JS})() !== null", timeout=timeout_ms)
        self.wait_idle()
        deadline = time.time() + timeout_ms / 1000
        while self.drawn_boom() is None:  # the 3D view has drawn the run
            if time.time() > deadline:
                raise AssertionError("the 3D view never drew the boom")
            self.page.wait_for_timeout(100)
        return self

    def wait_idle(self, timeout_ms: int = 90000):
        self.page.wait_for_function("() => window.Bokeh && Bokeh.documents.length > 0 && "
                                    "Bokeh.documents[0].is_idle !== false", timeout=timeout_ms)

    def errors(self):
        return [m for m in self.console if m[0] in ("error", "pageerror")]

    def text(self, selector: str) -> str:
        return self.page.locator(selector).first.inner_text()

    def peak_M_text(self) -> str:
        """The peak root moment shown in the summary card (4 significant digits)."""
        return self.page.evaluate(PEAK_JS)

    def wait_peak_is(self, want: str, timeout_ms: int = 90000) -> str:
        self.page.wait_for_function(f"(want) => ({PEAK_JS})() === want", arg=want, timeout=timeout_ms)
        return want

    def wait_peak_not(self, old: str, timeout_ms: int = 90000) -> str:
        self.page.wait_for_function(f"(old) => {{ const v = ({PEAK_JS})(); return v !== null && v !== old; }}",
                                    arg=old, timeout=timeout_ms)
        return self.peak_M_text()

    def source(self, name: str) -> dict:
        """Columns of the named Bokeh ColumnDataSource, as read in the browser's Bokeh document."""
        return self.page.evaluate(
            """(name) => {
                for (const doc of Bokeh.documents) {
                  for (const m of doc.all_models) {
                    if (m.name === name && m.data !== undefined) {
                      const out = {};
                      for (const [k, v] of (m.data instanceof Map ? m.data.entries() : Object.entries(m.data)))
                        out[k] = Array.from(v);
                      return out;
                    }
                  }
                }
                return null;
            }""", name)

    def wait_boom_changes(self, before, timeout_ms: int = 90000):
        """Wait until the boom trace of the 3D view differs from ``before``."""
        deadline = time.time() + timeout_ms / 1000
        while time.time() < deadline:
            now = self.drawn_boom()
            if now != before:
                return now
            self.page.wait_for_timeout(100)
        raise AssertionError("the 3D view did not change")

    def drawn_boom(self):
        """x, y, z of the boom as last drawn on the 3D view's canvas in the page (beam3d.js)."""
        return self.page.evaluate("() => { " + FIND_BY_CLASS_JS + """
            const canvas = findByClass(document, 'ws-beam3d-canvas');
            return canvas && canvas.__boom ? canvas.__boom : null; }""")


@pytest.fixture
def app(page, server):
    return AppPage(page, server["url"])
