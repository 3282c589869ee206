"""A sweep spec: parse and validate it, expand it into rows, and build each row's scenario.

A sweep spec (JSON, documented in ``docs/sweeps.md``)::

    {"base": "fig1",                                   # preset name, or a scenario object
     "set": {"deployment.hold_s": 300},                # optional overrides of the base
     "axes": [{"field": "deployment.duration_s", "values": [600, 900, 1200]},
              {"field": "spin.rate_deg_s", "range": [0.25, 2], "count": 8, "scale": "linear"}],
     "mode": "grid",                                   # or "random" (then "samples" and "seed")
     "samples": 1000, "seed": 0}

Every generated scenario goes through the one validator (``Scenario.from_dict``). The
pseudo-fields ``spin.rate_deg_s`` and ``spin.tilt`` map onto ``spin.omega_rad_s``.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..presets import PRESETS, preset
from ..scenario import MAX_JSON_BYTES, Scenario, ScenarioError, dotted_names, field_spec

MAX_SWEEP_ROWS = 100_000  # default cap on the number of rows in one sweep (the dashboard passes 2 500)
DEG = math.pi / 180.0

#: Pseudo-fields: derived axes that map onto ``spin.omega_rad_s`` (applied after the real fields).
PSEUDO_FIELDS: dict[str, str] = {
    "spin.rate_deg_s": "Spin rate |omega| in deg/s; the direction of the base spin.omega_rad_s is kept "
                       "(b1 if the base spin is zero). Value >= 0.",
    "spin.tilt": "Spin-axis tilt omega_3/|omega| (-1..1) with |omega| kept; the transverse part keeps "
                 "its direction in the b1-b2 plane (b1 if it is zero).",
}

METRIC_COLUMNS = ("peak_tip_x_m", "peak_tip_y_m", "peak_tip_deflection_m", "peak_root_moment_Nm",
                  "root_moment_ratio", "peak_link_rotation_rad")
RESULT_COLUMNS = METRIC_COLUMNS + ("linear_valid", "deployment_duration_s", "status", "error")
SPEC_KEYS = ("base", "set", "axes", "mode", "samples", "seed", "name", "description")
AXIS_KEYS = ("field", "values", "range", "count", "scale")

def field_kind(dotted: str) -> str | None:
    """Kind of a scenario field by its dotted JSON name ("float", "int", ...); "pseudo"; or None."""
    if dotted in PSEUDO_FIELDS:
        return "pseudo"
    spec = field_spec(dotted)
    return None if spec is None else spec.kind


def known_fields() -> list[str]:
    """Every field an axis may name: the scenario's dotted JSON names and the pseudo-fields."""
    return dotted_names() + list(PSEUDO_FIELDS)


NUMERIC_KINDS = ("float", "opt_float", "int", "float_or_list", "pseudo")


@dataclass(frozen=True)
class Axis:
    field: str
    values: tuple | None = None  # explicit values (grid: all of them; random: sampled uniformly)
    lo: float | None = None
    hi: float | None = None
    count: int | None = None
    scale: str = "linear"
    kind: str = "float"  # kind of the scenario field
    dtype: str = "float"  # column type: "float", "str" or "json"

    def grid_values(self) -> list:
        if self.values is not None:
            return list(self.values)
        if self.scale == "log":
            vals = np.geomspace(self.lo, self.hi, self.count)
        else:
            vals = np.linspace(self.lo, self.hi, self.count)
        if self.count >= 2:  # exact end points
            vals[0], vals[-1] = self.lo, self.hi
        return [self._cast(v) for v in vals]

    def sample(self, rng: np.random.Generator, n: int) -> list:
        if self.values is not None:
            idx = rng.integers(0, len(self.values), size=n)
            return [self.values[i] for i in idx]
        u = rng.random(n)
        if self.scale == "log":
            vals = np.exp(math.log(self.lo) + (math.log(self.hi) - math.log(self.lo)) * u)
        else:
            vals = self.lo + (self.hi - self.lo) * u
        return [self._cast(v) for v in vals]

    def _cast(self, v):
        return int(round(float(v))) if self.kind == "int" else float(v)

    def column_value(self, v):
        """The value as stored in the results table."""
        if self.dtype == "float":
            return float(v)
        if self.dtype == "str":
            return v
        return json.dumps(v, allow_nan=True)

    def normalized(self) -> dict:
        if self.values is not None:
            return {"field": self.field, "values": list(self.values)}
        out = {"field": self.field, "range": [self.lo, self.hi], "scale": self.scale}
        if self.count is not None:
            out["count"] = self.count
        return out


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec. Build with ``parse_spec`` / ``load_spec``."""

    base: dict  # validated scenario data (after "set")
    axes: tuple[Axis, ...]
    mode: str = "grid"
    samples: int | None = None
    seed: int = 0
    name: str = ""
    hash: str = ""
    n_rows: int = 0
    _samples: dict = field(default_factory=dict, repr=False, compare=False)  # random mode: field -> list

    @property
    def fields(self) -> list[str]:
        return [a.field for a in self.axes]

    @property
    def columns(self) -> list[str]:
        return ["row"] + self.fields + list(RESULT_COLUMNS)

    def normalized(self) -> dict:
        out = {"base": self.base, "axes": [a.normalized() for a in self.axes], "mode": self.mode}
        if self.mode == "random":
            out["samples"], out["seed"] = self.samples, self.seed
        return out

    def overrides(self, row: int) -> dict:
        """{field: value} of the axes at ``row`` (grid: first axis outermost, like nested loops)."""
        if not 0 <= row < self.n_rows:
            raise IndexError(f"row {row} is outside 0..{self.n_rows - 1}")
        if self.mode == "random":
            return {f: self._samples[f][row] for f in self.fields}
        out = {}
        for axis, values in zip(reversed(self.axes), reversed(self.grid)):
            row, i = divmod(row, len(values))
            out[axis.field] = values[i]
        return {f: out[f] for f in self.fields}

    @property
    def grid(self) -> list[list]:
        """Grid mode: the values of each axis, in axis order."""
        return self._samples["__grid__"]

    def scenario(self, row: int) -> Scenario:
        """The scenario at ``row`` (raises ScenarioError if the validator rejects it)."""
        return build_scenario(self.base, self.overrides(row))

    def axis_columns(self, row: int) -> dict:
        ov = self.overrides(row)
        return {a.field: a.column_value(ov[a.field]) for a in self.axes}


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite_number(v) -> bool:
    return _is_number(v) and math.isfinite(v)


def _parse_base(raw, errors) -> dict | None:
    if raw is None:
        errors.append(("base", "missing: give a preset name (" + ", ".join(PRESETS) + ") or a scenario object"))
        return None
    try:
        if isinstance(raw, str):
            return preset(raw).to_dict()
        if isinstance(raw, Scenario):
            return raw.to_dict()
        if isinstance(raw, dict):
            return Scenario.from_dict(raw).to_dict()
    except ScenarioError as exc:
        if isinstance(raw, str):
            errors.append(("base", f"unknown preset {raw!r} (known: {', '.join(PRESETS)}); or give a scenario object"))
        else:
            errors.extend((f"base.{f}", m) for f, m in exc.errors)
        return None
    errors.append(("base", f"expected a preset name or a scenario object, got {type(raw).__name__}"))
    return None


def _parse_axis(i: int, raw, cap: int, mode: str, errors) -> Axis | None:
    where = f"axes[{i}]"
    if not isinstance(raw, dict):
        errors.append((where, f"expected an object with field and values or range, got {type(raw).__name__}"))
        return None
    n_err = len(errors)
    for key in raw:
        if key not in AXIS_KEYS:
            errors.append((f"{where}.{key}", f"unknown key (known: {', '.join(AXIS_KEYS)})"))
    name = raw.get("field")
    kind = field_kind(name) if isinstance(name, str) else None
    if not isinstance(name, str):
        errors.append((f"{where}.field", "missing: the scenario field by its dotted JSON name, e.g. deployment.duration_s"))
    elif kind is None:
        errors.append((f"{where}.field", f"unknown field {name!r} (known: {', '.join(known_fields())})"))
    has_values, has_range = "values" in raw, "range" in raw
    if has_values == has_range:
        errors.append((where, "give exactly one of values (a list) or range ([lo, hi] with count)"))
        return None
    if has_values:
        values = raw["values"]
        if not isinstance(values, (list, tuple)) or not values:
            errors.append((f"{where}.values", "expected a non-empty list of values"))
            return None
        if len(values) > cap:
            errors.append((f"{where}.values", f"{len(values)} values is over the cap of {cap} rows"))
        for key in ("count", "scale"):
            if key in raw:
                errors.append((f"{where}.{key}", "only used with range"))
        if len(errors) > n_err:
            return None
        if all(_is_number(v) for v in values):
            dtype = "float"
        elif all(isinstance(v, str) for v in values):
            dtype = "str"
        else:
            dtype = "json"
        return Axis(field=name, values=tuple(copy.deepcopy(list(values))), kind=kind, dtype=dtype)
    rng = raw["range"]
    if kind is not None and kind not in NUMERIC_KINDS:
        errors.append((f"{where}.range", f"field {name!r} is not numeric; use values"))
    if not (isinstance(rng, (list, tuple)) and len(rng) == 2 and all(_finite_number(v) for v in rng)):
        errors.append((f"{where}.range", f"expected [lo, hi] (two finite numbers), got {rng!r}"))
        return None
    lo, hi = float(rng[0]), float(rng[1])
    if lo > hi:
        errors.append((f"{where}.range", f"lo {lo:g} is greater than hi {hi:g}"))
    scale = raw.get("scale", "linear")
    if scale not in ("linear", "log"):
        errors.append((f"{where}.scale", f"value {scale!r} is not one of linear, log"))
    elif scale == "log" and lo <= 0:
        errors.append((f"{where}.range", f"log scale needs lo > 0, got {lo:g}"))
    count = raw.get("count")
    if mode == "grid" or count is not None:
        if count is None:
            errors.append((f"{where}.count", "missing: the number of grid points over range"))
        elif isinstance(count, float) and count.is_integer():
            count = int(count)
        if count is not None and (not isinstance(count, int) or isinstance(count, bool) or not 1 <= count <= cap):
            errors.append((f"{where}.count", f"value {count!r} is not an integer in 1..{cap}"))
    if len(errors) > n_err:
        return None
    return Axis(field=name, lo=lo, hi=hi, count=count, scale=scale, kind=kind, dtype="float")


def parse_spec(raw: Any, cap: int = MAX_SWEEP_ROWS, base_dir: str | os.PathLike | None = None) -> SweepSpec:
    """Validate a sweep spec (a dict as read from JSON). Errors: ScenarioError naming the spec field.

    ``base_dir``: a string ``base`` that is not a preset is read as a scenario JSON file relative to it.
    """
    if isinstance(raw, SweepSpec):
        if raw.n_rows > cap:
            raise ScenarioError([("axes", f"the sweep has {raw.n_rows} rows, over the cap of {cap}")])
        return raw
    if not isinstance(raw, dict):
        raise ScenarioError([("(spec)", f"expected a JSON object, got {type(raw).__name__}")])
    errors: list[tuple[str, str]] = []
    for key in raw:
        if key not in SPEC_KEYS:
            errors.append((str(key), f"unknown key (known: {', '.join(SPEC_KEYS)})"))
    base_raw = raw.get("base")
    if isinstance(base_raw, str) and base_raw not in PRESETS and base_dir is not None:
        path = Path(base_dir) / base_raw
        if path.is_file():
            try:
                base_raw = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                errors.append(("base", f"cannot read scenario file {str(path)!r}: {exc}"))
                base_raw = None
        else:  # a mistyped path, not a mistyped preset, is the likelier slip here: name both
            errors.append(("base", f"{base_raw!r} is neither a preset ({', '.join(PRESETS)}) nor a scenario "
                                   f"file ({str(path)!r} is not a file; a path is relative to the spec file)"))
            base_raw = None
    base = _parse_base(base_raw, errors) if not (errors and base_raw is None) else None
    sets = raw.get("set", {})
    if not isinstance(sets, dict):
        errors.append(("set", f"expected an object of dotted-name overrides, got {type(sets).__name__}"))
    elif base is not None and sets:
        bad = [k for k in sets if field_kind(k) is None]
        if bad:
            errors.extend((f"set.{k}", f"unknown field (known: {', '.join(known_fields())})") for k in bad)
        else:
            try:
                base = build_scenario(base, sets).to_dict()
            except ScenarioError as exc:
                errors.extend((f"set.{f}", m) for f, m in exc.errors)
    mode = raw.get("mode", "grid")
    if mode not in ("grid", "random"):
        errors.append(("mode", f"value {mode!r} is not one of grid, random"))
        mode = "grid"
    samples, seed = raw.get("samples"), raw.get("seed", 0)
    if mode == "random":
        if isinstance(samples, float) and samples.is_integer():
            samples = int(samples)
        if samples is None:
            errors.append(("samples", "missing: the number of random scenarios (mode random)"))
        elif not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
            errors.append(("samples", f"value {samples!r} is not an integer >= 1"))
        elif samples > cap:
            errors.append(("samples", f"value {samples} is over the cap of {cap} rows"))
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            errors.append(("seed", f"value {seed!r} is not an integer >= 0"))
    else:  # a grid runs every combination of the axes: a sample count or seed would be ignored
        errors.extend((key, f"value {raw[key]!r} is used by mode random only (this spec's mode is grid)")
                      for key in ("samples", "seed") if key in raw)
    axes_raw = raw.get("axes")
    axes: list[Axis] = []
    if not isinstance(axes_raw, list) or not axes_raw:
        errors.append(("axes", "expected a non-empty list of axes ({\"field\": ..., \"values\": [...]} or "
                               "{\"field\": ..., \"range\": [lo, hi], \"count\": N})"))
    else:
        seen = set()
        for i, a in enumerate(axes_raw):
            axis = _parse_axis(i, a, cap, mode, errors)
            if axis is not None:
                if axis.field in seen:
                    errors.append((f"axes[{i}].field", f"field {axis.field!r} is already an axis"))
                seen.add(axis.field)
                axes.append(axis)
    if errors:
        raise ScenarioError(errors)
    extra: dict = {}
    if mode == "grid":
        grid = [a.grid_values() for a in axes]
        n_rows = math.prod(len(g) for g in grid)
        if n_rows > cap:
            sizes = " x ".join(str(len(g)) for g in grid)
            raise ScenarioError([("axes", f"the grid has {sizes} = {n_rows} rows, over the cap of {cap}")])
        extra["__grid__"] = grid
        samples = None
        seed = 0
    else:
        n_rows = samples
        rng = np.random.default_rng(seed)
        for a in axes:
            extra[a.field] = a.sample(rng, samples)
    spec = SweepSpec(base=base, axes=tuple(axes), mode=mode, samples=samples, seed=seed,
                     name=str(raw.get("name", "")), n_rows=n_rows, _samples=extra)
    digest = hashlib.sha256(json.dumps(spec.normalized(), sort_keys=True, separators=(",", ":"),
                                       allow_nan=True).encode()).hexdigest()[:16]
    object.__setattr__(spec, "hash", digest)
    return spec


def load_spec(spec: Any, cap: int = MAX_SWEEP_ROWS) -> SweepSpec:
    """A SweepSpec from a SweepSpec, a dict, or a path to a JSON spec file."""
    if isinstance(spec, (str, os.PathLike)):
        path = Path(spec)
        if not path.is_file():
            raise ValueError(f"sweep spec {str(path)!r} is not a file")
        text = path.read_bytes()
        if len(text) > MAX_JSON_BYTES * 10:
            raise ScenarioError([("(spec)", f"{len(text)} bytes is too large for a sweep spec")])
        try:
            raw = json.loads(text.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise ScenarioError([("(spec)", f"{path}: not valid JSON: {exc}")]) from None
        return parse_spec(raw, cap=cap, base_dir=path.parent)
    return parse_spec(spec, cap=cap)


def _derived_omega(spin: dict, pseudo: dict) -> list[float]:
    if spin.get("kind") == "table":
        f = next(iter(pseudo))
        raise ScenarioError([(f, "needs spin.kind constant or spinup (a table spin is not rescaled)")])
    w = spin.get("omega_rad_s")
    if not (isinstance(w, (list, tuple)) and len(w) == 3 and all(_finite_number(c) for c in w)):
        raise ScenarioError([("spin.omega_rad_s", f"value {w!r} is not a list of 3 finite numbers")])
    w = [float(c) for c in w]
    mag = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    u = [c / mag for c in w] if mag > 0 else [1.0, 0.0, 0.0]
    if "spin.tilt" in pseudo:
        t = pseudo["spin.tilt"]
        if not _finite_number(t) or not -1.0 <= t <= 1.0:
            raise ScenarioError([("spin.tilt", f"value {t!r} is out of range (allowed -1 <= tilt <= 1: omega_3/|omega|)")])
        tr = math.hypot(u[0], u[1])
        d1, d2 = (u[0] / tr, u[1] / tr) if tr > 0 else (1.0, 0.0)
        s = math.sqrt(max(0.0, 1.0 - t * t))
        u = [d1 * s, d2 * s, float(t)]
    if "spin.rate_deg_s" in pseudo:
        r = pseudo["spin.rate_deg_s"]
        if not _finite_number(r) or r < 0:
            raise ScenarioError([("spin.rate_deg_s", f"value {r!r} deg/s is out of range (allowed >= 0)")])
        mag = float(r) * DEG
    return [mag * c for c in u]


def build_scenario(base: dict | Scenario, overrides: dict) -> Scenario:
    """The base scenario with axis values (real fields first, then pseudo-fields).

    base: a Scenario, or scenario data (validated first). Only the changed fields and the
    cross-field rules are checked for each scenario (``Scenario.with_overrides``)."""
    base = base if isinstance(base, Scenario) else Scenario.from_dict(base)
    real = {d: v for d, v in overrides.items() if d not in PSEUDO_FIELDS}
    pseudo = {d: v for d, v in overrides.items() if d in PSEUDO_FIELDS}
    if pseudo:
        spin = {**base.spin, **{d[len("spin."):]: v for d, v in real.items() if d.startswith("spin.")}}
        real["spin.omega_rad_s"] = _derived_omega(spin, pseudo)
    return base.with_overrides(real)



def column_types(spec: SweepSpec) -> dict[str, str]:
    types = {"row": "int"}
    types.update({a.field: a.dtype for a in spec.axes})
    types.update({c: "float" for c in METRIC_COLUMNS})
    types.update(linear_valid="bool", deployment_duration_s="float", status="str", error="str", spec_hash="str")
    return types


