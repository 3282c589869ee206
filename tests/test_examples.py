"""The examples/ scripts run against the current API (README and docs/sweeps.md point users at them)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_fastest_deployment_ripple_rows():
    """Rows of the ripple table (docs/sweeps.md, "Limits"): one per duration, the 'meets' column true to
    its own peak, and the 0.1 s outputs' peak at least the 1 s outputs' (the 1 s times are among the
    0.1 s times, up to the rounding of k * 0.1)."""
    table = _load("fastest_deployment").ripple(172.0, half_width=1)
    head, rule, *rows = table.splitlines()
    assert head.startswith("| deployment.duration_s |") and rule.startswith("|---|")
    cells = [[c.strip() for c in row.strip("|").split("|")] for row in rows]
    assert [c[0] for c in cells] == ["171", "172", "173"]
    for duration, coarse, at, meets, fine in cells:
        coarse, fine = float(coarse), float(fine)
        assert meets == ("yes" if coarse <= 135 else "no")
        assert fine >= coarse - 0.01  # both printed to 0.01 N m
        assert 0 <= float(at) <= float(duration) + 600  # within the run: deployment then the 600 s hold
