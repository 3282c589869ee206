"""Limits: the value of one scenario field at which a set of requirements stops being met.

``limit(scenario, field, between=(a, b), require=[...])`` answers "how far may FIELD go from its
safe end before M / allowable, linear validity, ... fail?". Requirements are bounds on the sweep
table's result keys (``"root_moment_ratio<=0.5"``, ``"peak_tip_deflection_m<=2"``) or a yes/no key
given bare (``"linear_valid"``).

The search (docs/sweeps.md, "Limits"):

1. Both ends and ``scan - 2`` evenly spaced values inside are run as one batch (default 21 values,
   5 % of the range apart). The safe end is the end that meets every requirement; if both do, the
   lower end (``safe_end="low"`` / ``"high"`` chooses). Walking from the safe end, the first
   scanned value that fails and the one before it bracket the limit, so an unsafe band inside the
   range (a resonance) is found even when the far end is safe again, provided the band is wider
   than the scan spacing.
2. The bracket is bisected until it is at most ``tol`` (0.5 %) of the range wide. The limit is the
   last safe value: every value run between it and the safe end met the requirements.

Statuses: "limit" (a bracket was found), "all_safe" (every scanned value met the requirements),
"none_safe" (the safe end chosen, or both ends, fail). The runs go through the sweep runners
(in-process, or Dask with ``workers``/``scheduler``), so they are batched like a sweep's.
"""

from __future__ import annotations

import contextlib
import math
import re
from dataclasses import dataclass, field as dc_field
from typing import Any, Callable

from .scenario import Scenario, ScenarioError
from .sweep.run import check_workers, sweep_records
from .sweep.spec import METRIC_COLUMNS, NUMERIC_KINDS, build_scenario, field_kind, known_fields, load_spec

NUMERIC_KEYS = METRIC_COLUMNS + ("deployment_duration_s",)
BOOLEAN_KEYS = ("linear_valid",)
DEFAULT_SCAN = 21
DEFAULT_TOL = 0.005
# Integer fields whose valid values are multiples of a step: the search runs only those (the
# validator refuses an odd chain.modes: nu/2 modes per principal plane).
INT_STEP = {"chain.modes": 2}
_BOUND = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_.]*)\s*(<=|>=)\s*(\S+)\s*$")
_BARE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_.]*)\s*$")


@dataclass(frozen=True)
class Requirement:
    key: str
    op: str | None = None  # "<=", ">=", or None for a yes/no key that must be true
    bound: float | None = None

    def __str__(self) -> str:
        return self.key if self.op is None else f"{self.key}{self.op}{self.bound:g}"

    def margin(self, rec: dict) -> float:
        """How far inside the requirement a result is (< 0: failed), relative to the bound when it is nonzero."""
        v = rec.get(self.key)
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return -math.inf
        if self.op is None:
            return math.inf if bool(v) else -math.inf
        room = self.bound - v if self.op == "<=" else v - self.bound
        return room / abs(self.bound) if self.bound else room


def valid_keys_text() -> str:
    return ("bounds (KEY<=X, KEY>=X) on " + ", ".join(NUMERIC_KEYS) + "; yes/no keys given bare: "
            + ", ".join(BOOLEAN_KEYS))


def parse_requirement(text: Any, where: str = "require") -> Requirement:
    """``"key<=x"``, ``"key>=x"`` or a bare yes/no key. ScenarioError naming ``where`` and the valid keys."""
    if isinstance(text, Requirement):
        return text
    if not isinstance(text, str):
        raise ScenarioError([(where, f"expected a text like 'root_moment_ratio<=0.5', got {text!r} "
                                     f"(valid: {valid_keys_text()})")])
    m = _BOUND.match(text)
    if m:
        key, op, raw = m.groups()
        try:
            bound = float(raw)
        except ValueError:
            bound = math.nan
        if key in BOOLEAN_KEYS:
            raise ScenarioError([(where, f"{text!r}: {key} is a yes/no key: give it bare (valid: {valid_keys_text()})")])
        if key not in NUMERIC_KEYS:
            raise ScenarioError([(where, f"{text!r}: unknown key {key!r} (valid: {valid_keys_text()})")])
        if not math.isfinite(bound):
            raise ScenarioError([(where, f"{text!r}: bound {raw!r} is not a finite number (valid: {valid_keys_text()})")])
        return Requirement(key, op, bound)
    m = _BARE.match(text)
    if m and m.group(1) in BOOLEAN_KEYS:
        return Requirement(m.group(1))
    if m and m.group(1) in NUMERIC_KEYS:
        raise ScenarioError([(where, f"{text!r}: {m.group(1)} needs a bound, e.g. {m.group(1)}<=1 "
                                     f"(valid: {valid_keys_text()})")])
    what = f"unknown key {m.group(1)!r}" if m else "malformed requirement (expected KEY<=X, KEY>=X or a yes/no KEY)"
    raise ScenarioError([(where, f"{text!r}: {what} (valid: {valid_keys_text()})")])


def failures(reqs: list[Requirement], rec: dict) -> list[str]:
    """The requirements a result record fails, each with the value found ("" list: all met)."""
    if rec.get("status") != "ok":
        return [f"simulation failed: {rec.get('error', '')}"]
    out = []
    for r in reqs:
        if r.margin(rec) < 0:
            v = rec.get(r.key)
            out.append(f"{r} ({r.key} = {v:.6g})" if r.op is not None else f"{r} is false")
    return out


@dataclass
class LimitResult:
    status: str  # "limit", "all_safe", "none_safe"
    field: str
    between: tuple[float, float]
    requirements: list[str]
    safe_end: str | None  # "low" / "high": the end the search walked from
    limit: float | None  # the last safe value (status "limit"); None otherwise
    last_safe: float | None
    first_unsafe: float | None
    failed: list[str]  # what failed at first_unsafe (or at the safe end for none_safe)
    summary: dict | None  # Result.summary at the limit
    worst: dict | None  # the scanned value with the least margin: {"value", "requirement", "margin"}
    scan: dict  # {"points", "spacing"}
    tolerance: float
    runs: int
    safe_seen: list[float] = dc_field(default_factory=list)  # scanned values that met every requirement
    message: str = ""

    def to_dict(self) -> dict:
        """The answer as JSON-able data (non-finite numbers as None)."""
        return _jsonable({"status": self.status, "field": self.field, "between": list(self.between),
                "requirements": self.requirements, "safe_end": self.safe_end, "limit": self.limit,
                "last_safe": self.last_safe, "first_unsafe": self.first_unsafe, "failed": self.failed,
                "summary": self.summary, "worst": self.worst, "scan": self.scan, "tolerance": self.tolerance,
                "runs": self.runs, "safe_seen": self.safe_seen, "message": self.message})


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _plain(x):
    """A row record's value, JSON-able (NaN: None)."""
    return None if isinstance(x, float) and math.isnan(x) else x


def _check_field(name: Any, between: Any) -> tuple[str, float, float]:
    kind = field_kind(name) if isinstance(name, str) else None
    if kind is None:
        raise ScenarioError([("field", f"unknown field {name!r} (known: {', '.join(known_fields())})")])
    if kind not in NUMERIC_KINDS:  # chain.damping_ratio included: the search sets one value for every mode
        raise ScenarioError([("field", f"field {name!r} is not a number; a limit needs a numeric field")])
    ok = isinstance(between, (list, tuple)) and len(between) == 2 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in between)
    if not ok:
        raise ScenarioError([("between", f"expected two finite numbers (a, b), got {between!r}")])
    a, b = sorted(float(v) for v in between)
    if a == b:
        raise ScenarioError([("between", f"the range {a:g}..{b:g} is empty: give two different values")])
    return kind, a, b


def limit(scenario: Scenario | dict | str, field: str, between, require, *, scan: int = DEFAULT_SCAN,
          tol: float = DEFAULT_TOL, safe_end: str = "auto", workers: int | None = 0, scheduler=None,
          progress: Callable[[int, int], Any] | None = None) -> LimitResult:
    """The limit of ``field`` over ``between`` under ``require`` (see the module docstring).

    scenario: a Scenario, scenario data or a preset name. scan: values run first (>= 3, both ends
    included). tol: the final bracket width as a fraction of the range. safe_end: "auto", "low" or
    "high". workers / scheduler: as for ``sweep`` (0: in-process; N: a LocalCluster of N workers,
    started once for the whole search; an address or Client: that cluster). progress(runs, planned)
    after each batch.
    """
    from .presets import preset
    from .simulate import simulate

    reqs = [parse_requirement(r, f"require[{i}]") for i, r in enumerate(
        [require] if isinstance(require, (str, Requirement)) else list(require or []))]
    if not reqs:
        raise ScenarioError([("require", f"give at least one requirement (valid: {valid_keys_text()})")])
    kind, a, b = _check_field(field, between)
    if not isinstance(scan, int) or isinstance(scan, bool) or not 3 <= scan <= 1001:
        raise ScenarioError([("scan", f"value {scan!r} is not an integer in 3..1001")])
    if not (isinstance(tol, (int, float)) and 0 < tol < 1):
        raise ScenarioError([("tol", f"value {tol!r} is out of range (allowed 0 < tol < 1, a fraction of the range)")])
    if safe_end not in ("auto", "low", "high"):
        raise ScenarioError([("safe_end", f"value {safe_end!r} is not one of auto, low, high")])
    check_workers(workers)
    base = (preset(scenario) if isinstance(scenario, str) else
            scenario if isinstance(scenario, Scenario) else Scenario.from_dict(scenario)).to_dict()
    step = INT_STEP.get(field, 1)
    cast = (lambda v: step * int(round(v / step))) if kind == "int" else float
    for end in (a, b):  # a range the validator refuses is an input error, not an unsafe result
        build_scenario(base, {field: cast(end)})
    if cast(a) == cast(b):
        raise ScenarioError([("between", f"the range {a:g}..{b:g} holds one value of {field}, {cast(a)} "
                                         f"(its values are multiples of {step}): give a wider range")])

    width = b - a
    step_min = max(tol * width, float(step) if kind == "int" else 0.0)
    planned = scan + math.ceil(math.log2(max(width / (scan - 1) / max(step_min, 1e-300), 1.0))) + 1
    seen: dict[float, dict] = {}

    with contextlib.ExitStack() as stack:
        client = scheduler
        if scheduler is None and workers:
            from distributed import Client

            from .sweep.run import local_cluster

            cluster = stack.enter_context(local_cluster(workers))
            client = stack.enter_context(Client(cluster))

        def run(values: list[float]) -> None:
            new = [v for v in dict.fromkeys(values) if v not in seen]
            if not new:
                return
            spec = load_spec({"base": base, "axes": [{"field": field, "values": new}]}, cap=len(new))
            records, _ = sweep_records(spec, scheduler=client, workers=None if client is not None else 0)
            for v, rec in zip(new, records):
                seen[v] = {k: _plain(rec.get(k)) for k in spec.columns}
            if progress is not None:
                progress(len(seen), planned)

        grid = sorted({cast(a + (b - a) * i / (scan - 1)) for i in range(scan)})
        grid[0], grid[-1] = cast(a), cast(b)
        run(grid)
        ok = {v: not failures(reqs, seen[v]) for v in grid}
        lo_ok, hi_ok = ok[grid[0]], ok[grid[-1]]
        requested = safe_end
        if safe_end == "auto":
            safe_end = "high" if (hi_ok and not lo_ok) else "low"
        walk = grid if safe_end == "low" else grid[::-1]

        def margin_of(v):
            rec = seen[v]
            if rec.get("status") != "ok":
                return -math.inf, "simulation failed"
            return min(((r.margin(rec), str(r)) for r in reqs), key=lambda x: x[0])

        worst_v = min(grid, key=lambda v: margin_of(v)[0])
        wm, wr = margin_of(worst_v)
        worst = {"value": worst_v, "requirement": wr, "margin": wm if math.isfinite(wm) else None,
                 **({k: seen[worst_v].get(k) for k in NUMERIC_KEYS + BOOLEAN_KEYS})}
        common = dict(field=field, between=(a, b), requirements=[str(r) for r in reqs], worst=worst,
                      scan={"points": len(grid), "spacing": (grid[-1] - grid[0]) / (len(grid) - 1)}, tolerance=tol,
                      safe_seen=[v for v in grid if ok[v]])
        if not ok[walk[0]]:
            inside = [v for v in grid[1:-1] if ok[v]]
            msg = ("no safe value in range" if not inside else
                   f"neither end is safe ({len(inside)} scanned values inside are: narrow the range)")
            if requested != "auto" and ok[walk[-1]]:
                msg = f"the {safe_end} end is not safe (the other end is: try safe_end='{'high' if safe_end == 'low' else 'low'}')"
            return LimitResult(status="none_safe", safe_end=safe_end, limit=None, last_safe=None, first_unsafe=walk[0],
                               failed=failures(reqs, seen[walk[0]]), summary=None, runs=len(seen),
                               message=msg, **common)
        first_bad = next((i for i, v in enumerate(walk) if not ok[v]), None)
        if first_bad is None:
            return LimitResult(status="all_safe", safe_end=safe_end, limit=None, last_safe=None, first_unsafe=None,
                               failed=[], summary=None, runs=len(seen), message="the whole range is safe", **common)
        good, bad = walk[first_bad - 1], walk[first_bad]
        while abs(bad - good) > step_min * (1 + 1e-9):
            mid = cast(0.5 * (good + bad))
            if mid in (good, bad):
                break
            run([mid])
            if failures(reqs, seen[mid]):
                bad = mid
            else:
                good = mid
        summary = simulate(build_scenario(base, {field: good})).summary
        note = ""
        if ok[walk[-1]]:
            note = f"; the {'high' if safe_end == 'low' else 'low'} end is safe again (an unsafe band inside the range)"
        return LimitResult(status="limit", safe_end=safe_end, limit=good, last_safe=good, first_unsafe=bad,
                           failed=failures(reqs, seen[bad]), summary=summary, runs=len(seen) + 1,
                           message=f"limit {good:.6g} (last safe), {bad:.6g} first unsafe{note}", **common)


__all__ = ["limit", "LimitResult", "Requirement", "parse_requirement", "failures", "NUMERIC_KEYS", "BOOLEAN_KEYS"]
