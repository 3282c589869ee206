"""``limit`` over fields other than a plain float: chain.modes, the one integer field (the search runs
only mode counts the validator takes, even: nu/2 modes per principal plane, so a refused odd count is
never reported as the limit), and chain.damping_ratio (one value or one per mode in a scenario; the
search sets one value for every mode)."""

from __future__ import annotations

import pytest

import wispsim
from wispsim import ScenarioError


def test_the_search_runs_even_mode_counts_only():
    """Fig. 1's peak M grows with the modes kept (2: 10.23, 4: 10.64, 6: 10.70 N m), so M <= 10.6 holds at
    2 modes and fails at 4; 3 (refused by the validator) used to be 'first unsafe'."""
    res = wispsim.limit("fig1", "chain.modes", (2, 6), ["peak_root_moment_Nm<=10.6"])
    assert (res.status, res.limit, res.first_unsafe) == ("limit", 2, 4)
    assert res.failed == ["peak_root_moment_Nm<=10.6 (peak_root_moment_Nm = 10.6379)"]
    assert res.scan == {"points": 3, "spacing": 2.0}
    assert res.summary["peak_root_moment_Nm"] == pytest.approx(10.2315, abs=1e-4)


def test_a_loose_requirement_holds_over_the_whole_range():
    res = wispsim.limit("fig1", "chain.modes", (2, 6), ["peak_root_moment_Nm<=135"])
    assert res.status == "all_safe" and res.safe_seen == [2, 4, 6]


def test_a_range_with_one_valid_value_is_an_input_error():
    with pytest.raises(ScenarioError) as info:
        wispsim.limit("fig1", "chain.modes", (3, 5), ["linear_valid"])
    assert info.value.errors == [("between", "the range 3..5 holds one value of chain.modes, 4 "
                                             "(its values are multiples of 2): give a wider range")]


def test_the_least_damping_that_keeps_the_moment_down():
    """A 300 s Fig. 1 deployment: peak M falls as the damping rises (70.5 N m undamped, 52.6 at 0.05),
    so M <= 60 N m holds from the high end down to a limit; each side of it checked by a direct run."""
    base = wispsim.preset("fig1").with_overrides({"deployment.duration_s": 300.0,
                                                   "chain.damping_ratio": [0.1, 0.1, 0.1, 0.1]})
    res = wispsim.limit(base, "chain.damping_ratio", (0.0, 0.2), ["peak_root_moment_Nm<=60"])
    assert (res.status, res.safe_end) == ("limit", "high")
    assert 0 < res.limit - res.first_unsafe <= 0.005 * 0.2 * (1 + 1e-9)
    peak = {z: wispsim.simulate(base.with_overrides({"chain.damping_ratio": z})).summary["peak_root_moment_Nm"]
            for z in (res.limit, res.first_unsafe)}
    assert peak[res.limit] <= 60 < peak[res.first_unsafe]
    assert res.summary["peak_root_moment_Nm"] == peak[res.limit]
