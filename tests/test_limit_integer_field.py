"""``limit`` over chain.modes, the one integer field: the search runs only mode counts the validator
takes (even: nu/2 modes per principal plane), so a refused odd count is never reported as the limit."""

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
