"""Load test: many concurrent dashboard sessions against one `panel serve app` (one or more processes).

    .venv/bin/python benchmarks/load_test.py                      # 20 sessions for 60 s, think 5 s
    .venv/bin/python benchmarks/load_test.py --procs 1,2          # the same against 1, then 2 processes
    .venv/bin/python benchmarks/load_test.py --sessions 30 --duration 120 --json out.json

What it does, all on the loopback interface and bounded in count and time:

1. starts `panel serve app` on 127.0.0.1 (a free port) in its own process group, with small
   `--check-unused-sessions` / `--unused-session-lifetime` so closed sessions are discarded quickly,
   and `--num-procs N` with --procs N > 1 (the kernel spreads connections over the N processes;
   each session lives in the one its websocket reached), and waits for `/liveness`;
2. opens N sessions with `bokeh.client.pull_session`, --open-concurrency at a time (each builds
   the app on the server, as a browser tab does), and tells the server each one is rendered
   (Bokeh's DocumentReady event, as BokehJS does); every session then reads the server's messages
   continuously on its own thread, like a browser tab;
3. in every session, repeatedly sets the ω1 value (the slider's number box, as a user typing a
   value) and measures the update latency: from setting the value until the summary in that
   session's document changes. Each session stops after --duration seconds or --max-updates
   updates; one update may take at most --update-timeout seconds (else it counts as an error);
4. counts errors: exceptions and lost connections in the clients, update time-outs, the app's error
   banner ("alert-danger") appearing, and ERROR/Traceback lines in the server's log;
5. reports p50/p95/max latency, updates, errors and the server's RSS (the process and its
   children): idle, with the sessions open, at the end of the load, peak, and after the sessions
   were closed and the server had discarded them (it logs its session count once a second);
   with --rounds R, steps 2-5 run R times against the same server (memory must level off);
6. stops the server (SIGTERM to its group, SIGKILL after 30 s) and reports how long that took.

Exit code 0 when there were no errors. `tests/test_load.py` (marked slow) runs 2 rounds of
20 sessions × 15 s.

Finding the widgets: by stable hooks on the Bokeh models, a tag or CSS class the app sets
(ω1 slider: tag "omega1" or class "ws-w-omega1_deg_s"; summary pane: tag "summary" or class
"ws-summary"); failing that, by structure (the Row holding the "ω₁ (deg/s)" label and its number
box, and the HTML pane holding the summary cards).

Driving a slider from bokeh.client: the client sets the number box's `value` and, as the browser
does when an edit is committed, its `value_throttled` (readonly on the Python side, so it is set
through the property descriptor); the app reacts to `value_throttled`.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import pkgutil
import re
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MIB = 1024 * 1024


# ------------------------------------------------------------------------------------------------
# The server
# ------------------------------------------------------------------------------------------------
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """One `panel serve app` process on 127.0.0.1, in its own process group."""

    def __init__(self, port: int, check_ms: int, lifetime_ms: int, num_threads: int, workdir: Path,
                 app: Path = ROOT / "app", num_procs: int = 1):
        self.port = port
        self.num_procs = num_procs
        self.app_name = app.name
        self.url = f"http://127.0.0.1:{port}"
        self.log_path = workdir / "server.log"
        panel = Path(sys.executable).with_name("panel")
        cmd = [str(panel), "serve", str(app.relative_to(ROOT)) if app.is_relative_to(ROOT) else str(app), "--address", "127.0.0.1", "--port", str(port),
               "--allow-websocket-origin", f"127.0.0.1:{port}", "--liveness",
               "--check-unused-sessions", str(check_ms), "--unused-session-lifetime", str(lifetime_ms),
               "--stats-log-frequency", "1000", "--log-level", "debug"]
        if num_threads > 0:
            cmd += ["--num-threads", str(num_threads)]
        if num_procs > 1:
            cmd += ["--num-procs", str(num_procs)]
        # a throw-away library; the modal-table cache stays the user's (content-addressed, atomic writes)
        env = dict(os.environ, WISPSIM_LIBRARY=str(workdir / "library.sqlite3"), BOKEH_RESOURCES="server")
        self.cmd = cmd
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True)

    def wait_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}:\n{self.log_text()[-3000:]}")
            try:
                with urllib.request.urlopen(self.url + "/liveness", timeout=2) as r:
                    if r.status == 200:
                        return
            except OSError:
                pass
            time.sleep(0.25)
        raise TimeoutError("server did not answer /liveness")

    def rss(self) -> int:
        import psutil

        try:
            p = psutil.Process(self.proc.pid)
            procs = [p, *p.children(recursive=True)]
            return sum(q.memory_info().rss for q in procs if q.is_running())
        except psutil.NoSuchProcess:
            return 0

    def cpu_s(self) -> float:
        """CPU seconds (user + system) used so far by the server and its children."""
        import psutil

        try:
            p = psutil.Process(self.proc.pid)
            total = 0.0
            for q in [p, *p.children(recursive=True)]:
                t = q.cpu_times()
                total += t.user + t.system
            return total
        except psutil.NoSuchProcess:
            return 0.0

    def log_text(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def session_count(self, since: int = 0) -> int | None:
        """Sessions held, from the server's stats log (after ``since``): each process logs '/app has N
        sessions with M unused' once a second (forked processes all under the parent's pid), so the
        sum of the last line of each of the ``num_procs`` processes is taken as the last that many lines."""
        found = re.findall(rf"/{self.app_name} has (\d+) sessions with (\d+) unused", self.log_text()[since:])
        return sum(int(n) for n, _ in found[-self.num_procs:]) if found else None

    def error_lines(self) -> list[str]:
        return [ln for ln in self.log_text().splitlines()
                if re.search(r"\bERROR\b|Traceback|Exception in callback|Task exception", ln)]

    def stop(self, grace_s: float = 30.0) -> int | None:
        """SIGTERM to the group, SIGKILL after ``grace_s``; ``self.shutdown_s`` is how long it took."""
        t0 = time.monotonic()
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
            except ProcessLookupError:
                pass
        try:  # anything left in the group (worker processes)
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self._log.close()
        self.shutdown_s = time.monotonic() - t0
        return self.proc.returncode


# ------------------------------------------------------------------------------------------------
# The clients
# ------------------------------------------------------------------------------------------------
def import_panel_models() -> None:
    """bokeh.client must know Panel's (and its extensions') model classes to read the document."""
    import panel  # noqa: F401
    import panel.models

    for mod in pkgutil.iter_modules(panel.models.__path__):
        try:
            importlib.import_module(f"panel.models.{mod.name}")
        except Exception:  # noqa: BLE001 - optional extensions (e.g. vtk) may not import
            pass


def drop_patches_before_pull() -> None:
    """Make bokeh.client treat the server's patches as BokehJS does: those that arrive before the
    session's document was pulled are dropped (the pulled document already includes them). The app
    builds a page in parts right after the session is made; bokeh.client would apply those early
    patches to its still empty document and fail on the unknown models."""
    from bokeh.client.session import ClientSession

    if getattr(ClientSession, "_wispsim_browser_like", False):
        return
    pull, handle_patch = ClientSession.pull, ClientSession._handle_patch

    def pulled(self):
        pull(self)
        self._pulled = True

    def patch_if_pulled(self, message):
        if getattr(self, "_pulled", False):
            handle_patch(self, message)

    ClientSession.pull, ClientSession._handle_patch = pulled, patch_if_pulled
    ClientSession._wispsim_browser_like = True


def import_app_models(app: Path) -> None:
    """...and the app's own component (the 3D view, app/beam3d.py), as a browser loads its JS.
    Panel names its model after the class and a per-process count, so it is imported once, by the
    module name the server uses."""
    if str(app) not in sys.path:
        sys.path.insert(0, str(app))
    importlib.import_module("beam3d")


# Stable hooks on the app's widgets (Bokeh `tags` or `css_classes`, which Panel passes to the model).
OMEGA1_HOOKS = ("omega1", "ws-w-omega1_deg_s")
SUMMARY_HOOKS = ("summary", "ws-summary")


def _hooked(model, hooks) -> bool:
    marks = [t for t in (getattr(model, "tags", None) or []) if isinstance(t, str)]
    marks += list(getattr(model, "css_classes", None) or [])
    return any(h in marks for h in hooks)


def find_models(doc):
    """(number box of the ω1 slider, summary pane, error-banner candidates) in a session document."""
    from bokeh.models import Div, Slider, Spinner

    models = list(doc.models)
    spinner = summary = None
    for m in models:
        if spinner is None and _hooked(m, OMEGA1_HOOKS):
            # the number box in the hooked container (the app listens to its value), else the slider
            refs = [m, *m.references()]
            spinner = (next((r for r in refs if isinstance(r, Spinner)), None)
                       or next((r for r in refs if isinstance(r, Slider)), None))
        if summary is None and _hooked(m, SUMMARY_HOOKS):
            summary = m
    if spinner is None:  # structure: the Row with the "ω₁ (deg/s)" label and the slider's number box
        labels = [m for m in models if isinstance(m, Div) and str(m.text).startswith("ω₁")]
        for m in models:
            kids = getattr(m, "children", None)
            if labels and isinstance(kids, list) and labels[0] in kids:
                spinner = next((k for k in kids if isinstance(k, Spinner)), None)
                if spinner is not None:
                    break
    if summary is None:
        summary = next((m for m in models if type(m).__name__ == "HTML" and "ws-card" in str(m.text)), None)
    if spinner is None or summary is None:
        raise LookupError(f"could not find the ω1 input ({spinner}) or the summary ({summary}) in the document; "
                          "the app should tag them: tags=['omega1'] and tags=['summary']")
    alerts = [m for m in models if "alert" in (getattr(m, "css_classes", None) or [])]
    return spinner, summary, alerts


@dataclass
class SessionStats:
    index: int
    open_s: float = float("nan")
    latencies: list[float] = field(default_factory=list)
    starts: list[float] = field(default_factory=list)  # when each update was asked for (time.monotonic)
    errors: list[str] = field(default_factory=list)


def _text(model) -> str:
    return str(getattr(model, "text", ""))


def announce_document_ready(doc) -> None:
    """Tell the server the page is rendered, as BokehJS does once a browser has built the document.

    Panel marks the session loaded on this event (``pn.state.loaded``, ``pn.state.onload``); until
    then ``pn.io.unlocked()`` does not hold events, and an app that changes Bokeh models from a
    background task gets "_pending_writes should be non-None" errors. A bokeh.client session that
    skips this is not a faithful stand-in for a browser tab.
    """
    from bokeh.document.events import MessageSentEvent
    from bokeh.events import DocumentReady

    doc.callbacks.trigger_on_change(MessageSentEvent(doc, "bokeh_event", DocumentReady()))


class SessionDriver:
    """One client session, driven like a browser tab: its thread keeps reading the server's
    messages all the time (the session's own IOLoop), and everything that touches the session's
    document runs on that loop, as callbacks.

    Why not ``session.force_roundtrip()`` in a polling loop: while bokeh.client (3.9) waits for a
    reply it drops every other incoming message, PATCH-DOC included; and a client that does not read
    between polls lets the server's socket back up, which is not how a browser behaves.
    """

    def __init__(self, stats: SessionStats, url: str, max_updates: int, update_timeout: float, think_s: float,
                 open_gate: threading.Semaphore | None = None):
        self.stats, self.url = stats, url
        self.open_gate = open_gate or threading.Semaphore(1_000)
        self.max_updates, self.update_timeout, self.think_s = max_updates, update_timeout, think_s
        self.opened, self.done = threading.Event(), threading.Event()
        self.closing = False
        self.session = self.loop = None
        self.stop_at = float("inf")
        self._pending = None  # (value, summary text before, t0, time-out handle)
        self._k = 0
        # distinct ω1 values (deg/s) per session; consecutive ones differ
        self.values = [round(0.4 + 0.1 * ((stats.index * 7 + k * 3) % 16), 2) for k in range(16)]
        self.thread = threading.Thread(target=self._main, daemon=True, name=f"session-{stats.index}")

    # -- thread ------------------------------------------------------------------------------
    def _main(self) -> None:
        from bokeh.client import pull_session

        try:
            with self.open_gate:  # a few tabs open at a time: each page build holds the server's loop
                t0 = time.perf_counter()
                self.session = pull_session(url=self.url)
                self.stats.open_s = time.perf_counter() - t0
            self.spinner, self.summary, self.alerts = find_models(self.session.document)
            self.loop = self.session._connection.io_loop
            self.session.document.on_change(self._on_change)
            announce_document_ready(self.session.document)
        except Exception as exc:  # noqa: BLE001 - every failure is an error in the report
            self.stats.errors.append(f"open: {exc!r}")
            if self.session is not None:
                self.session.close()
            self.opened.set()
            self.done.set()
            return
        self.opened.set()
        conn = self.session._connection
        try:
            # Read continuously, as a browser does. Not conn.loop_until_closed(): bokeh.client's
            # read loop awaits itself once per message, so a long-running loop ends in a
            # RecursionError after a few hundred messages; restarting it every 100 unwinds the chain.
            while conn.connected:
                seen = [0]

                def some_messages_or_closed(seen=seen):
                    seen[0] += 1
                    return seen[0] > 100 or not conn.connected

                conn._loop_until(some_messages_or_closed)
        except Exception as exc:  # noqa: BLE001
            self.stats.errors.append(f"client loop: {exc!r}")
        if not self.closing:
            self.stats.errors.append(f"disconnected by the server ({self.session.error_reason})")
        self.done.set()

    # -- called from the main thread (thread-safe: IOLoop.add_callback) -------------------------
    def go(self, stop_at: float) -> None:
        if self.loop is not None and not self.done.is_set():
            self.loop.add_callback(self._go, stop_at)

    def close(self) -> None:
        self.closing = True
        if self.loop is not None:
            self.loop.add_callback(self.session.close)

    # -- on the session's loop ---------------------------------------------------------------
    def _go(self, stop_at: float) -> None:
        self.stop_at = stop_at
        self._next_update()

    def _next_update(self) -> None:
        if self.closing or time.monotonic() >= self.stop_at or len(self.stats.latencies) >= self.max_updates:
            self.done.set()
            return
        new = self.values[self._k % len(self.values)]
        self._k += 1
        if abs(new - float(self.spinner.value or 0)) < 1e-9:
            new = self.values[self._k % len(self.values)]
            self._k += 1
        before = _text(self.summary)
        t0 = time.perf_counter()
        self._pending = (new, before, t0, self.loop.call_later(self.update_timeout, self._on_timeout))
        self.spinner.value = new
        # what the browser sends when an edit is committed; readonly on the Python side
        self.spinner.lookup("value_throttled")._set(self.spinner, None, new)

    def _on_change(self, event) -> None:
        if self._pending is None:
            return
        new, before, t0, handle = self._pending
        if _text(self.summary) == before:
            return
        self.stats.latencies.append(time.perf_counter() - t0)
        self.stats.starts.append(time.monotonic() - (time.perf_counter() - t0))
        self.loop.remove_timeout(handle)
        self._pending = None
        for a in self.alerts:
            if "alert-danger" in (a.css_classes or []) and a.visible:
                self.stats.errors.append(f"error banner after ω1 = {new}: {_text(a)[:200]}")
                break
        self.loop.call_later(self.think_s, self._next_update)

    def _on_timeout(self) -> None:
        if self._pending is None:
            return
        new = self._pending[0]
        self._pending = None
        self.stats.errors.append(f"update to ω1 = {new} timed out after {self.update_timeout:g} s")
        self.done.set()  # this session stops updating (it stays connected until closed)


def percentile(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    xs = sorted(xs)
    i = (len(xs) - 1) * q
    lo, hi = int(i), min(int(i) + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (i - lo)


# ------------------------------------------------------------------------------------------------
# The run
# ------------------------------------------------------------------------------------------------
def _own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system


def _one_round(server: Server, rnd: int, sessions: int, duration: float, max_updates: int, update_timeout: float,
               think_s: float, check_ms: int, cleanup_timeout: float, open_concurrency: int, log) -> dict:
    out: dict = {"round": rnd}
    stats = [SessionStats(i) for i in range(sessions)]
    url = f"{server.url}/{server.app_name}"
    gate = threading.Semaphore(open_concurrency)
    drivers = [SessionDriver(st, url, max_updates, update_timeout, think_s, gate) for st in stats]
    t_open = time.perf_counter()
    for d in drivers:
        d.thread.start()
    open_deadline = time.monotonic() + 1200
    for d in drivers:
        d.opened.wait(timeout=max(0.0, open_deadline - time.monotonic()))
    out["open_all_s"] = time.perf_counter() - t_open
    out["rss_sessions_open_mib"] = server.rss() / MIB
    if all(d.opened.is_set() for d in drivers):
        log(f"round {rnd}: {sessions} sessions open in {out['open_all_s']:.1f} s, RSS "
            f"{out['rss_sessions_open_mib']:.0f} MiB; load for {duration:g} s")
        stop_at = time.monotonic() + duration
        cpu0, own0, t0 = server.cpu_s(), _own_cpu_s(), time.monotonic()
        out["load_started_at"] = t0
        for d in drivers:
            d.go(stop_at)
        time.sleep(duration)
        wall = time.monotonic() - t0
        out["server_cpu_cores"] = (server.cpu_s() - cpu0) / wall  # 1.0 = one core busy all the time
        out["client_cpu_cores"] = (_own_cpu_s() - own0) / wall
        out["machine_load_avg"] = os.getloadavg()[0]
    else:
        stats[0].errors.append("not every session opened within 1200 s")
    # wait for the updates still in flight (each is bounded by the update time-out)
    end_wait = time.monotonic() + update_timeout + 5
    for d in drivers:
        d.done.wait(timeout=max(0.0, end_wait - time.monotonic()))
    out["rss_end_of_load_mib"] = server.rss() / MIB
    log_mark = len(server.log_text())
    for d in drivers:
        d.close()
    for d in drivers:
        d.thread.join(timeout=30)
    log(f"round {rnd}: sessions closed (RSS {server.rss() / MIB:.0f} MiB); waiting for the server to discard them")
    deadline = time.monotonic() + cleanup_timeout
    while time.monotonic() < deadline and server.session_count(since=log_mark) != 0:
        time.sleep(0.5)
    out["sessions_left_after_cleanup"] = server.session_count(since=log_mark)
    time.sleep(max(2.0, 2 * check_ms / 1000))
    out["rss_after_cleanup_mib"] = server.rss() / MIB
    lat = [x for st in stats for x in st.latencies]
    opens = [st.open_s for st in stats if st.open_s == st.open_s]
    go_at = out.get("load_started_at", 0.0)
    out.update(
        latencies=lat,
        first_latencies=[st.latencies[0] for st in stats if st.latencies],
        timeline=sorted((round(t - go_at, 3), round(x, 4)) for st in stats for t, x in zip(st.starts, st.latencies)),
        errors=[f"round {rnd} session {st.index}: {e}" for st in stats for e in st.errors],
        updates=len(lat), updates_per_session_min=min((len(st.latencies) for st in stats), default=0),
        open_p50_s=percentile(opens, 0.5), open_max_s=max(opens) if opens else float("nan"),
    )
    return out


def run(sessions: int = 20, duration: float = 60.0, max_updates: int = 1000, update_timeout: float = 60.0,
        think_s: float = 0.5, check_ms: int = 1000, lifetime_ms: int = 3000, num_threads: int = 0,
        rounds: int = 1, open_concurrency: int = 2, cleanup_timeout: float = 60.0, app: Path = ROOT / "app",
        num_procs: int = 1, log=print) -> dict:
    """Run the load test; returns the report (see ``format_report``). Bounded: every wait has a limit."""
    assert 1 <= sessions <= 200 and 0 < duration <= 3600 and 1 <= max_updates <= 100_000 and 1 <= rounds <= 10
    import_panel_models()
    import_app_models(Path(app).resolve())
    drop_patches_before_pull()
    workdir = Path(tempfile.mkdtemp(prefix="wispsim-load-"))
    server = Server(free_port(), check_ms, lifetime_ms, num_threads, workdir, app=Path(app).resolve(),
                    num_procs=num_procs)
    report: dict = {"sessions": sessions, "duration_s": duration, "think_s": think_s, "rounds": rounds,
                    "num_threads": num_threads, "num_procs": num_procs, "server_cmd": " ".join(server.cmd[1:])}
    peak = [0]
    sampling = threading.Event()

    def sampler():
        while not sampling.wait(0.5):
            peak[0] = max(peak[0], server.rss())

    errors: list[str] = []
    per_round: list[dict] = []
    try:
        server.wait_ready()
        time.sleep(1.0)
        report["rss_idle_mib"] = server.rss() / MIB
        threading.Thread(target=sampler, daemon=True).start()
        log(f"server up at {server.url} (pid {server.proc.pid}), RSS {report['rss_idle_mib']:.0f} MiB")
        for rnd in range(1, rounds + 1):
            per_round.append(_one_round(server, rnd, sessions, duration, max_updates, update_timeout, think_s,
                                        check_ms, cleanup_timeout, open_concurrency, log))
            errors += per_round[-1].pop("errors")
        sampling.set()
        report["rss_peak_mib"] = max(peak[0], server.rss()) / MIB
    except Exception as exc:  # noqa: BLE001 - reported, never hidden
        errors.append(f"load test: {exc!r}")
    finally:
        sampling.set()
        errors += [f"server log: {ln}" for ln in server.error_lines()]
        report["server_exit_code"] = server.stop()
        report["server_shutdown_s"] = server.shutdown_s
        report["server_log"] = str(server.log_path)
    lat = [x for r in per_round for x in r.pop("latencies")]
    first = [x for r in per_round for x in r.pop("first_latencies")]
    later = sorted(lat)
    for x in first:  # the latencies of each session's second and later updates
        later.remove(x)
    last = per_round[-1] if per_round else {}
    report.update(
        updates=len(lat),
        updates_per_session_min=min((r["updates_per_session_min"] for r in per_round), default=0),
        latency_p50_s=percentile(lat, 0.50), latency_p95_s=percentile(lat, 0.95),
        latency_max_s=max(lat) if lat else float("nan"),
        first_update_p50_s=percentile(first, 0.50), first_update_max_s=max(first) if first else float("nan"),
        later_updates_p95_s=percentile(later, 0.95),
        latency_mean_s=statistics.fmean(lat) if lat else float("nan"),
        throughput_updates_per_s=len(lat) / (duration * max(len(per_round), 1)),
        open_p50_s=percentile([r["open_p50_s"] for r in per_round], 0.5),
        open_max_s=max((r["open_max_s"] for r in per_round), default=float("nan")),
        server_cpu_cores=last.get("server_cpu_cores", float("nan")),
        client_cpu_cores=last.get("client_cpu_cores", float("nan")),
        machine_load_avg=last.get("machine_load_avg", float("nan")),
        cpu_count=os.cpu_count(),
        rss_sessions_open_mib=last.get("rss_sessions_open_mib", 0.0),
        rss_end_of_load_mib=last.get("rss_end_of_load_mib", 0.0),
        rss_after_cleanup_mib=last.get("rss_after_cleanup_mib", 0.0),
        rss_after_cleanup_by_round_mib=[r["rss_after_cleanup_mib"] for r in per_round],
        sessions_left_after_cleanup=last.get("sessions_left_after_cleanup"),
        rounds_detail=per_round,
        errors=len(errors), error_messages=errors[:50],
    )
    return report


def format_report(r: dict) -> str:
    nan = float("nan")
    lines = [
        f"sessions {r['sessions']} × {r['duration_s']:g} s × {r['rounds']} round(s) "
        f"(think {r['think_s']:g} s, --num-threads {r['num_threads']}, server processes {r.get('num_procs', 1)})",
        f"updates {r.get('updates', 0)} ({r.get('throughput_updates_per_s', 0):.2f}/s; "
        f"fewest in one session {r.get('updates_per_session_min', 0)})",
        f"update latency p50 {r.get('latency_p50_s', nan):.2f} s, p95 {r.get('latency_p95_s', nan):.2f} s, "
        f"max {r.get('latency_max_s', nan):.2f} s",
        f"each session's first update (all at once, right after the pages opened) p50 "
        f"{r.get('first_update_p50_s', nan):.2f} s, max {r.get('first_update_max_s', nan):.2f} s; "
        f"the later updates' p95 {r.get('later_updates_p95_s', nan):.2f} s",
        f"session open p50 {r.get('open_p50_s', nan):.2f} s, max {r.get('open_max_s', nan):.2f} s",
        f"CPU during the load (cores busy): server {r.get('server_cpu_cores', nan):.2f}, this client "
        f"{r.get('client_cpu_cores', nan):.2f}; machine load average {r.get('machine_load_avg', nan):.1f} "
        f"on {r.get('cpu_count')} cores (other work on the machine slows both)",
        f"errors {r.get('errors', '?')}",
        f"server RSS MiB: idle {r.get('rss_idle_mib', 0):.0f}, sessions open {r.get('rss_sessions_open_mib', 0):.0f}, "
        f"end of load {r.get('rss_end_of_load_mib', 0):.0f}, peak {r.get('rss_peak_mib', 0):.0f}, "
        "after close + cleanup " + ", ".join(f"{x:.0f}" for x in r.get("rss_after_cleanup_by_round_mib", []))
        + f" (by round; sessions left: {r.get('sessions_left_after_cleanup')})",
        f"server exit code {r.get('server_exit_code')} after SIGTERM, {r.get('server_shutdown_s', nan):.1f} s "
        "(SIGKILL after 30 s)",
    ]
    lines += [f"  ! {e}" for e in r.get("error_messages", [])[:20]]
    return "\n".join(lines)


DOCS = ROOT / "docs" / "docker.md"
# the A/B of this change, measured with this script alternating the two apps (see capacity_section)
BEFORE_AFTER = ("five pairs of runs at load average 2.1-5.5 gave p95 1.31 / 2.96, 1.82 / 1.92, 1.57 / 0.83, "
                "3.25 / 3.80 and 1.75 / 1.39 s (after / before; the first two with one solver process and no other "
                "change, the last with all of them), and the later updates' p95 0.29 / 1.21, 0.25 / 1.20, "
                "0.45 / 0.62, 0.51 / 1.33 and 1.18 / 0.27 s. The later updates gained in four pairs of five; the "
                "first updates, which set the p95, are slower or faster with the machine's load (p50 0.8-4.7 s "
                "in either code) more than with the change")
SECTION = "## Capacity / scale-out"


def capacity_section(reports: list[dict], command: str) -> str:
    """The "Capacity / scale-out" section of docs/docker.md: one row per server-process count."""
    r0 = reports[0]
    rows = [f"| {r['num_procs']} | {r['latency_p50_s']:.2f} / {r['latency_p95_s']:.2f} / {r['latency_max_s']:.2f} s | "
            f"{r['first_update_p50_s']:.2f} / {r['first_update_max_s']:.2f} s | {r['later_updates_p95_s']:.2f} s | "
            f"{r['throughput_updates_per_s']:.2f} | {r['errors']} | {r['open_p50_s']:.1f} s | "
            f"{r['server_cpu_cores']:.2f} | {r['rss_peak_mib']:.0f} MiB | {r['machine_load_avg']:.1f} |" for r in reports]
    return "\n".join([
        SECTION, "",
        f"Measured with `{command}` (written by its `--write-docs`): {r0['sessions']} sessions, each opened "
        "like a browser tab (bokeh.client, which reads every message the server sends) and changing ω₁ "
        f"every {r0['think_s']:g} s after its previous update arrived, for {r0['duration_s']:g} s; the latency is "
        "from setting the value to the summary changing in that session. The runs are one after the other on "
        f"the same {r0['cpu_count']}-core machine, which other work shared (its load average at the end of each "
        "run is in the table, and slows every figure: compare the rows, not machines).", "",
        "| server processes | update latency p50 / p95 / max | each session's first update p50 / max | "
        "later updates p95 | updates/s | errors | session open p50 | server CPU (cores busy) | server RSS, peak "
        "| machine load |",
        "|---|---|---|---|---|---|---|---|---|---|", *rows, "", *_summary_lines(reports),
        "- The p95 is set by each session's first update: every session changes ω₁ at the same moment, right "
        "after the last pages opened, while those pages' parts below the fold are still being built (the "
        "columns apart). Each part of a page is made in the server's one builder thread (app/offloop.py) "
        "while the event loop answers the other sessions, the parts of a page being opened ahead of the "
        "parts below the fold; a session's runs wait for its part under way, and its parts below the fold "
        "wait for its runs (5 s at most) and for the other sessions' (1 s at most). With two builder threads "
        "and no order between the parts, the last pages opened waited for their plots behind the other "
        "pages' parts, and their first updates took up to 4-7 s (alternating runs, load 5-6).",
        "- The runs solve in worker processes of each server process (app/solver_pool.py; "
        "`WISPSIM_SOLVER_PROCS`, default 2, at most the cores): in threads of the server, the solver (~15 ms "
        "of CPU for a Fig. 1 run with the continuous beam's peaks beside it) held the interpreter lock about "
        "a third of the server's time (sampled with py-spy), and every session's update waited for it. A "
        "worker costs ~100 MiB (in the RSS column).",
        "- Measured alternating with the code before the solver processes (`--procs 1`, the same machine and "
        "hour): " + BEFORE_AFTER + ".",
        "- One process runs every session's Python (building pages, validating, serialising updates) on one "
        "event loop and the page builder's thread, which share its interpreter lock: it uses at most about "
        "one core. `WISPSIM_PROCS=N` (docker/serve.sh: `panel serve --num-procs N`) starts N processes on the "
        "same port; the kernel hands each new connection to one of them and a session lives in the process "
        "its websocket reached. Use at most one per core.",
        "- A browser's page request and its websocket are two connections: when they reach different "
        "processes, the second builds the session again from the link (the URL's scenario and the sign-in "
        "travel in the session token) and the first is discarded after `WISPSIM_UNUSED_SESSION_LIFETIME_MS`. "
        "About half the page opens then cost two session builds.",
        "- Each process has its own sessions, memory and nonlinear-check worker; the scenario library is the "
        "one SQLite file on the volume, so every process lists the same entries.",
        "- Stopping: the parent exits on SIGTERM without waiting for the workers; `docker stop` ends the whole "
        "container. Outside Docker, signal the process group (`kill -TERM -PGID`), as `tests/test_load.py` does.",
        "- More than one machine: run a container per machine behind a reverse proxy that keeps a client on "
        "one backend (e.g. nginx `ip_hash`) and proxies the websocket upgrade; not tested here.",
        "",
    ])


def _summary_lines(reports: list[dict]) -> list[str]:
    by = {}
    for r in reports:
        by.setdefault(r["num_procs"], []).append(r)
    lines = []
    if len(by) > 1:
        lines.append("Medians over the runs of each count: " + "; ".join(
            f"{n} process{'es' if n > 1 else ''}: p50 {statistics.median(r['latency_p50_s'] for r in rs):.2f} s, "
            f"p95 {statistics.median(r['latency_p95_s'] for r in rs):.2f} s, "
            f"{statistics.median(r['throughput_updates_per_s'] for r in rs):.2f} updates/s"
            for n, rs in sorted(by.items())) + ".")
    if 1 in by and 2 in by:
        p95 = {n: statistics.median(r["latency_p95_s"] for r in by[n]) for n in (1, 2)}
        cpu = max(r["server_cpu_cores"] for r in reports)
        rss = {n: statistics.median(r["rss_peak_mib"] for r in by[n]) for n in (1, 2)}
        lines.append(f"What the second process buys here: p95 {p95[2]:.2f} s against {p95[1]:.2f} s "
                     f"({p95[2] / p95[1]:.2f}x), for {rss[2]:.0f} MiB against {rss[1]:.0f} MiB (its own solver "
                     f"workers and sessions). The server used at most {cpu:.2f} of a core on average over a run: "
                     "the first updates' burst, not a lasting load, sets the p95 here, and a second process helps "
                     "where the event loop stays busy (more sessions, more cores).")
    errors = [(r["num_procs"], e) for r in reports for e in r.get("error_messages", [])]
    if errors:
        lines.append(f"Errors: {len(errors)} of {sum(r['updates'] for r in reports)} updates, "
                     + "; ".join(f"{e} ({n} process{'es' if n > 1 else ''})" for n, e in errors[:5]) + ".")
    return lines + [""] if lines else []


def write_docs(reports: list[dict], command: str) -> None:
    """Replace (or append) the section in docs/docker.md; the rest of the file is left as it is."""
    text = DOCS.read_text(encoding="utf-8")
    section = capacity_section(reports, command)
    if SECTION in text:
        head, _, rest = text.partition(SECTION)
        nxt = rest.find("\n## ")
        text = head + section + ("\n" + rest[nxt + 1:] if nxt >= 0 else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    DOCS.write_text(text, encoding="utf-8")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=20)
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of load per session")
    ap.add_argument("--max-updates", type=int, default=1000, help="cap on updates per session")
    ap.add_argument("--update-timeout", type=float, default=60.0)
    ap.add_argument("--think", type=float, default=5.0, help="pause between a session's updates (s)")
    ap.add_argument("--procs", default="1", help="server processes (panel serve --num-procs); a list such as "
                    "1,2 runs the test once per entry, one after the other")
    ap.add_argument("--num-threads", type=int, default=0, help="panel serve --num-threads (0: off, the image's default)")
    ap.add_argument("--open-concurrency", type=int, default=2, help="sessions opening at the same time")
    ap.add_argument("--rounds", type=int, default=1, help="open/load/close rounds against the same server")
    ap.add_argument("--check-unused-sessions", type=int, default=1000, help="ms")
    ap.add_argument("--unused-session-lifetime", type=int, default=3000, help="ms")
    ap.add_argument("--app", type=Path, default=ROOT / "app", help="the Panel app directory (default: app/)")
    ap.add_argument("--json", type=Path, help="write the report as JSON here")
    ap.add_argument("--write-docs", action="store_true",
                    help='write the "Capacity / scale-out" section of docs/docker.md from this run')
    a = ap.parse_args(argv)
    reports = []
    for procs in [int(x) for x in a.procs.split(",")]:
        reports.append(run(sessions=a.sessions, duration=a.duration, max_updates=a.max_updates,
                           update_timeout=a.update_timeout, think_s=a.think, num_threads=a.num_threads,
                           rounds=a.rounds, open_concurrency=a.open_concurrency, check_ms=a.check_unused_sessions,
                           lifetime_ms=a.unused_session_lifetime, app=a.app, num_procs=procs))
        print(format_report(reports[-1]), flush=True)
    if a.json:
        a.json.write_text(json.dumps(reports[0] if len(reports) == 1 else reports, indent=2))
    if a.write_docs:
        args = argv if argv is not None else sys.argv[1:]
        if "--json" in args:  # where this run kept its JSON is no part of the docs
            i = args.index("--json")
            args = args[:i] + args[i + 2:]
        write_docs(reports, " ".join(["python benchmarks/load_test.py", *args]))
    return 0 if all(r.get("errors") == 0 for r in reports) else 1


if __name__ == "__main__":
    sys.exit(main())
