"""Numbers the docs state about the code are the code's."""

from __future__ import annotations

import re
from pathlib import Path

from wispsim.result import LINEAR_VALIDITY_ROTATION_RAD

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_nonlinear_md_states_the_validity_flag_the_results_use():
    """docs/nonlinear.md's reading of the calibration says what the flag is set to; the summaries'
    linear_valid uses that value (a user reads the doc to know when a run is flagged)."""
    text = " ".join((DOCS / "nonlinear.md").read_text(encoding="utf-8").split())
    sentence = re.search(r"The linear model's validity flag \(`LINEAR_VALIDITY_ROTATION_RAD`[^.]*\.\d+ rad", text)
    assert sentence is not None
    stated = float(re.search(r"(\d+\.\d+) rad$", sentence.group(0)).group(1))
    assert stated == LINEAR_VALIDITY_ROTATION_RAD
