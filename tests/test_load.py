"""Load: 20 concurrent sessions against one `panel serve app` (benchmarks/load_test.py), loopback only.

Two rounds of 20 sessions × ~15 s of ω1 updates each, against the same server. Asserts no errors
(client exceptions, update time-outs, error banners, server tracebacks), that every session got
updates, that the server discarded every closed session, and that memory after the second round's
cleanup is not runaway: within a bounded ratio of the first round's (a per-session leak would add
20 sessions' worth each round). Numbers are printed (`pytest -s`) and not asserted as timings.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def _load_test_module():
    spec = importlib.util.spec_from_file_location("wispsim_load_test", ROOT / "benchmarks" / "load_test.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


MAX_CLEANUP_GROWTH = 1.3  # RSS after round 2's cleanup / after round 1's


def test_twenty_sessions_no_errors_and_memory_levels_off(tmp_path):
    if not (ROOT / "app" / "main.py").exists():
        pytest.skip("app/main.py does not exist yet")
    lt = _load_test_module()
    report = lt.run(sessions=20, duration=15.0, rounds=2, max_updates=200, update_timeout=120.0, think_s=0.5,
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
