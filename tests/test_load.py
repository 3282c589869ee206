"""Load: 20 concurrent sessions against one `panel serve app` (benchmarks/load_test.py), loopback only;
and the scale-out setting (several server processes from docker/serve.sh).

Two rounds of 20 sessions × ~15 s of ω1 updates each, against the same server. Asserts no errors
(client exceptions, update time-outs, error banners, server tracebacks), that every session got
updates, that the server discarded every closed session, and that memory after the second round's
cleanup is not runaway: within a bounded ratio of the first round's (a per-session leak would add
20 sessions' worth each round). Numbers are printed (`pytest -s`) and not asserted as timings.
"""

from __future__ import annotations

import html
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest

import wispsim

ROOT = Path(__file__).resolve().parents[1]
sys.path.append(str(ROOT / "benchmarks"))
import load_test as lt  # noqa: E402

pytestmark = pytest.mark.slow


MAX_CLEANUP_GROWTH = 1.3  # RSS after round 2's cleanup / after round 1's


def test_twenty_sessions_no_errors_and_memory_levels_off(tmp_path):
    """A busy team: 20 sessions, each changing omega1 every 5 s, two rounds: no disconnect or error
    banner, memory levels off, as in docs/docker.md ("Capacity / scale-out"). Every update reaches its
    summary: before app/panel_patches.py about one in 200-500 was left in Panel's write queue and timed
    out."""
    report = lt.run(sessions=20, duration=30.0, rounds=2, max_updates=200, update_timeout=120.0, think_s=5.0,
                    check_ms=1000, lifetime_ms=3000, num_threads=0)  # the image's default
    text = lt.format_report(report)
    print("\n" + text)
    (tmp_path / "load-report.json").write_text(json.dumps(report, indent=2))

    assert report["errors"] == 0, text
    assert report["updates_per_session_min"] >= 1, text
    assert report["sessions_left_after_cleanup"] == 0, text
    first, second = report["rss_after_cleanup_by_round_mib"]
    assert second <= MAX_CLEANUP_GROWTH * first, text
    assert report["server_exit_code"] == 0, text


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_script_with_two_processes_serves_sessions_from_both(tmp_path):
    """Scale-out as documented (docs/docker.md, "Capacity / scale-out"): docker/serve.sh with
    WISPSIM_PROCS=2 runs two server processes on one port; sessions opened against it come from
    both, each shows its link's scenario computed by the core, and SIGTERM to the group ends all."""
    import psutil
    from bokeh.client import pull_session

    lt.import_panel_models()
    lt.import_app_models(ROOT / "app")
    lt.drop_patches_before_pull()
    port = _free_port()
    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}", WISPSIM_PROCS="2",
               WISPSIM_ADDRESS="127.0.0.1", WISPSIM_PORT=str(port), WISPSIM_ALLOW_WEBSOCKET_ORIGIN=f"127.0.0.1:{port}",
               WISPSIM_LIBRARY=str(tmp_path / "library.sqlite3"), WISPSIM_LOG_LEVEL="debug")
    log_path = tmp_path / "server.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([str(ROOT / "docker" / "serve.sh"), "--stats-log-frequency", "500"], cwd=ROOT, env=env,
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while True:
            assert proc.poll() is None, log_path.read_text()[-3000:]
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/liveness", timeout=5)
                break
            except OSError:
                assert time.monotonic() < deadline, "no /liveness answer in 120 s:\n" + log_path.read_text()[-3000:]
                time.sleep(0.5)
        workers = psutil.Process(proc.pid).children()
        assert len(workers) == 2, [w.cmdline() for w in workers]
        want = {name: f"{wispsim.simulate(wispsim.preset(name)).summary['peak_root_moment_Nm']:.4g}"
                for name in ("fig1", "fig2")}
        names = [("fig1", "fig2")[i % 2] for i in range(8)]
        shown: dict[tuple[int, int], object] = {}
        release = threading.Event()

        def hold_session(key, name, opened):
            # Each session opened, read and closed in its own thread (a bokeh.client session belongs to
            # the event loop of the thread that made it), all open together, as a team does: the kernel
            # hands each connection to a process waiting in accept, so one after another on an idle
            # server may all reach the same process.
            session = None
            try:
                session = pull_session(url=f"http://127.0.0.1:{port}/app", arguments={"preset": name})
                _, summary, _ = lt.find_models(session.document)
                found = re.search(r'ws-peak-M">([^<]*)<', html.unescape(summary.text))
                shown[key] = found.group(1) if found else summary.text[:300]
            except Exception as exc:  # noqa: BLE001 - reported by the main thread's assertion
                shown[key] = exc
            opened.wait()
            release.wait(180)
            if session is not None:
                session.close()

        threads = []
        try:
            # A process that wakes first accepts every connection already waiting: a batch that all
            # reached one process is followed by another (at most three), the first ones held open.
            for batch in range(3):
                opened = threading.Barrier(len(names) + 1, timeout=180)
                new = [threading.Thread(target=hold_session, args=((batch, i), name, opened), daemon=True)
                       for i, name in enumerate(names)]
                threads += new
                for t in new:
                    t.start()
                opened.wait()
                for i, name in enumerate(names):
                    assert shown[batch, i] == want[name], (name, shown[batch, i])
                # each open session is a websocket held by the worker process that serves it
                held = {w.pid: sum(1 for c in w.net_connections("tcp") if c.laddr.port == port and c.status == "ESTABLISHED")
                        for w in workers}
                if all(n >= 1 for n in held.values()):
                    break
            assert all(n >= 1 for n in held.values()) and sum(held.values()) >= len(threads), held
        finally:
            release.set()
            for t in threads:
                t.join(60)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(30)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(proc.pid, signal.SIGKILL)
    gone, alive = psutil.wait_procs(workers, timeout=30)  # SIGTERM reached the whole group
    for p in alive:
        p.kill()
    assert not alive, f"worker processes still running 30 s after SIGTERM to the group: {alive}"
