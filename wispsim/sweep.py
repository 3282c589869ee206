"""Parameter sweeps: grids or random samples of scenarios, run in-process or on Dask.

A sweep spec (JSON, documented in ``docs/sweeps.md``)::

    {"base": "fig1",                                   # preset name, or a scenario object
     "set": {"deployment.hold_s": 300},                # optional overrides of the base
     "axes": [{"field": "deployment.duration_s", "values": [600, 900, 1200]},
              {"field": "spin.rate_deg_s", "range": [0.25, 2], "count": 8, "scale": "linear"}],
     "mode": "grid",                                   # or "random" (then "samples" and "seed")
     "samples": 1000, "seed": 0}

``sweep(spec)`` returns a pandas DataFrame with one row per scenario (``ROW_COLUMNS``). Every
generated scenario goes through the one validator (``Scenario.from_dict``); a scenario that is
rejected or whose simulation raises is a row with ``status == "error"`` and the error text, and
the sweep goes on. Results can be written incrementally (``out=``: ``.csv`` appended and fsynced
per chunk, or ``.parquet`` as a directory of part files written atomically per chunk) and an
interrupted sweep resumed (``resume=True``) from the rows already written: rows are keyed by row
index and the spec hash, and a file written by a different spec is refused.

Back ends: in-process (``simulate`` per scenario in chunks; the default for small sweeps) or Dask
distributed (``workers=N`` starts a ``LocalCluster``; ``scheduler="tcp://host:8786"`` uses an
existing one). Dask tasks are CHUNKS of scenarios (``run_chunk``, importable on any worker that
has ``wispsim`` installed), so the per-task overhead is paid once per chunk.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import io
import itertools
import json
import math
import os
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from .presets import PRESETS, preset
from .scenario import FIELDS, MAX_JSON_BYTES, Scenario, ScenarioError

MAX_SWEEP_ROWS = 100_000  # default cap on the number of rows in one sweep (the dashboard passes 2 500)
AUTO_DASK_ROWS = 2_000  # with neither scheduler nor workers given, larger sweeps start a LocalCluster
MAX_CHUNK = 250  # scenarios per chunk (Dask task / write unit), at most
MAX_ERROR_CHARS = 2_000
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


# --------------------------------------------------------------------------------------------
# The spec
# --------------------------------------------------------------------------------------------
def _field_kind(dotted: str) -> str | None:
    """Kind of a scenario field by its dotted JSON name ("float", "int", ...); "pseudo"; or None."""
    if dotted in PSEUDO_FIELDS:
        return "pseudo"
    section, _, name = dotted.rpartition(".")
    if section not in FIELDS or (section == "" and "." in dotted):
        return None
    spec = FIELDS[section].get(name)
    return None if spec is None else spec.kind


def known_fields() -> list[str]:
    """Every field an axis may name: the scenario's dotted JSON names and the pseudo-fields."""
    out = [name if not section else f"{section}.{name}" for section, fields in FIELDS.items() for name in fields]
    return out + list(PSEUDO_FIELDS)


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
    kind = _field_kind(name) if isinstance(name, str) else None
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
    base = _parse_base(base_raw, errors) if not (errors and base_raw is None) else None
    sets = raw.get("set", {})
    if not isinstance(sets, dict):
        errors.append(("set", f"expected an object of dotted-name overrides, got {type(sets).__name__}"))
    elif base is not None and sets:
        bad = [k for k in sets if _field_kind(k) is None]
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


# --------------------------------------------------------------------------------------------
# Scenarios and the unit of work (runs on workers: keep importable and free of globals)
# --------------------------------------------------------------------------------------------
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


def build_scenario(base: dict, overrides: dict) -> Scenario:
    """The base scenario data with axis values (real fields first, then pseudo-fields), validated once."""
    raw = copy.deepcopy(base)
    pseudo = {}
    for dotted, value in overrides.items():
        if dotted in PSEUDO_FIELDS:
            pseudo[dotted] = value
            continue
        section, _, name = dotted.rpartition(".")
        (raw.setdefault(section, {}) if section else raw)[name] = copy.deepcopy(value)
    if pseudo:
        spin = raw.get("spin", {})
        spin["omega_rad_s"] = _derived_omega(spin, pseudo)
    return Scenario.from_dict(raw)


def _error_text(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".replace("\r", " ").replace("\n", " ")
    return text[:MAX_ERROR_CHARS]


def run_chunk(base: dict, items: list[tuple[int, dict]]) -> list[dict]:
    """Build, validate and simulate a chunk of scenarios: one result record per (row, overrides).

    The Dask task and the in-process unit of work (same code, so both give identical floats). A
    rejected or failing scenario gives a record with status "error"; nothing raises.
    """
    from .simulate import simulate

    out = []
    with np.errstate(over="ignore", invalid="ignore"):  # a divergence is reported as an error row
        for row, overrides in items:
            rec: dict = {"row": int(row)}
            try:
                s = simulate(build_scenario(base, overrides)).summary
            except Exception as exc:  # recorded per scenario: the sweep goes on
                rec.update({c: None for c in METRIC_COLUMNS}, linear_valid=None, deployment_duration_s=None,
                           status="error", error=_error_text(exc))
            else:
                rec.update({c: float(s[c]) for c in METRIC_COLUMNS}, linear_valid=bool(s["linear_valid"]),
                           deployment_duration_s=float(s["deployment_duration_s"]), status="ok", error="")
            out.append(rec)
    return out


# --------------------------------------------------------------------------------------------
# Output sinks: incremental writes and resume
# --------------------------------------------------------------------------------------------
def _column_types(spec: SweepSpec) -> dict[str, str]:
    types = {"row": "int"}
    types.update({a.field: a.dtype for a in spec.axes})
    types.update({c: "float" for c in METRIC_COLUMNS})
    types.update(linear_valid="bool", deployment_duration_s="float", status="str", error="str", spec_hash="str")
    return types


class _Sink:
    def __init__(self, path: Path, spec: SweepSpec):
        self.path, self.spec = path, spec
        self.columns = spec.columns + ["spec_hash"]
        self.types = _column_types(spec)

    def _refuse(self, found: str):
        raise ValueError(f"--out {str(self.path)!r} was written by a different sweep spec (hash {found}; this spec "
                         f"is {self.spec.hash}); choose another --out or remove it")

    def _existing(self, resume: bool) -> bool:
        if not self.path.exists():
            return False
        if not resume:
            raise ValueError(f"--out {str(self.path)!r} already exists; pass --resume to continue that sweep, "
                             "or choose another --out")
        return True


class CsvSink(_Sink):
    """CSV, one line per row, appended and fsynced per chunk; floats written with repr (exact)."""

    def open(self, resume: bool) -> dict[int, dict]:
        done: dict[int, dict] = {}
        if self._existing(resume) and self.path.stat().st_size:
            data = self.path.read_bytes()
            if not data.endswith(b"\n"):  # an interrupted write: drop the partial last line
                data = data[: data.rfind(b"\n") + 1]
                with open(self.path, "r+b") as fh:
                    fh.truncate(len(data))
            reader = csv.reader(io.StringIO(data.decode("utf-8"), newline=""))
            header = next(reader, None)
            if header is None:
                return done
            if "spec_hash" not in header or "row" not in header:
                raise ValueError(f"--out {str(self.path)!r} is not a wispsim sweep table (no row/spec_hash columns)")
            if header != self.columns:
                self._refuse("unknown: other columns")
            for line in reader:
                if len(line) != len(header):
                    continue
                rec = {c: _from_text(v, self.types[c]) for c, v in zip(header, line)}
                if rec["spec_hash"] != self.spec.hash:
                    self._refuse(rec["spec_hash"])
                done.setdefault(rec["row"], rec)
        if not self.path.exists() or not self.path.stat().st_size:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "w", encoding="utf-8", newline="") as fh:
                csv.writer(fh).writerow(self.columns)
        return done

    def write(self, records: list[dict]):
        buf = io.StringIO()
        w = csv.writer(buf)
        for rec in records:
            w.writerow([_to_text(rec.get(c)) for c in self.columns])
        with open(self.path, "a", encoding="utf-8", newline="") as fh:
            fh.write(buf.getvalue())
            fh.flush()
            os.fsync(fh.fileno())


def _to_text(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _from_text(v: str, kind: str):
    if kind == "int":
        return int(v)
    if kind == "float":
        return None if v == "" else float(v)
    if kind == "bool":
        return None if v == "" else v == "True"
    return v


class ParquetSink(_Sink):
    """A directory ``NAME.parquet/`` of ``part-NNNNNN.parquet`` files, one per chunk, each written to a
    hidden temporary name and renamed (atomic), plus ``_sweep.json`` (spec hash and spec). pandas and
    pyarrow read the directory as one table (``pd.read_parquet(path)``)."""

    def _schema(self):
        import pyarrow as pa

        pa_type = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string(), "json": pa.string()}
        return pa.schema([(c, pa_type[self.types[c]]) for c in self.columns])

    def open(self, resume: bool) -> dict[int, dict]:
        import pyarrow.parquet as pq

        done: dict[int, dict] = {}
        meta = self.path / "_sweep.json"
        self.seq = 0
        if self._existing(resume):
            if not self.path.is_dir() or not meta.is_file():
                raise ValueError(f"--out {str(self.path)!r} exists and is not a wispsim sweep directory "
                                 "(no _sweep.json)")
            found = json.loads(meta.read_text(encoding="utf-8")).get("spec_hash")
            if found != self.spec.hash:
                self._refuse(found)
            for part in sorted(self.path.glob("part-*.parquet")):
                self.seq = max(self.seq, int(part.stem.split("-")[1]) + 1)
                for rec in pq.read_table(part).to_pylist():
                    if rec.get("spec_hash") != self.spec.hash:
                        self._refuse(rec.get("spec_hash"))
                    done.setdefault(rec["row"], rec)
        else:
            self.path.mkdir(parents=True)
            tmp = self.path / "._sweep.json.tmp"
            tmp.write_text(json.dumps({"spec_hash": self.spec.hash, "spec": self.spec.normalized()}, indent=1,
                                      allow_nan=True), encoding="utf-8")
            os.replace(tmp, meta)
        return done

    def write(self, records: list[dict]):
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist([{c: r.get(c) for c in self.columns} for r in records], schema=self._schema())
        name = f"part-{self.seq:06d}.parquet"
        self.seq += 1
        tmp = self.path / f".{name}.tmp"
        pq.write_table(table, tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, self.path / name)


def _open_sink(out, spec: SweepSpec, resume: bool):
    path = Path(out)
    if path.suffix == ".csv":
        sink = CsvSink(path, spec)
    elif path.suffix == ".parquet":
        sink = ParquetSink(path, spec)
    else:
        raise ValueError(f"--out {str(path)!r}: must end with .csv or .parquet")
    return sink, sink.open(resume)


# --------------------------------------------------------------------------------------------
# Back ends
# --------------------------------------------------------------------------------------------
def _chunks(seq: list, size: int) -> list[list]:
    return [seq[i : i + size] for i in range(0, len(seq), size)]


def _run_inprocess(spec: SweepSpec, todo: list[int], chunk_size: int | None) -> Iterator[tuple[list, Any]]:
    size = chunk_size or max(1, min(100, math.ceil(len(todo) / 100)))
    for rows in _chunks(todo, size):
        yield rows, run_chunk(spec.base, [(r, spec.overrides(r)) for r in rows])


#: Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers. That pins glibc's mmap threshold,
#: so every large array a simulation allocates is a fresh mmap: measured +50 % CPU per scenario
#: (page faults, system time). Our LocalCluster leaves the variable unset (glibc's default).
WORKER_UNSET_ENV = ("MALLOC_TRIM_THRESHOLD_",)


def local_cluster(n_workers: int | None = None, **kwargs):
    """A ``LocalCluster`` for sweeps: N single-threaded worker processes, no dashboard, and without
    the nanny's MALLOC_TRIM_THRESHOLD_ (see WORKER_UNSET_ENV). Use it as a context manager."""
    import dask
    from distributed import LocalCluster

    saved = {k: os.environ.pop(k) for k in WORKER_UNSET_ENV if k in os.environ}
    try:
        with dask.config.set({f"distributed.nanny.pre-spawn-environ.{k}": None for k in WORKER_UNSET_ENV}):
            # no dashboard; the scheduler's small HTTP server (health, metrics) on a free port, not 8787
            opts = dict(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None,
                        scheduler_kwargs={"dashboard_address": ":0"})
            return LocalCluster(**{**opts, **kwargs})
    finally:
        os.environ.update(saved)


def _run_dask(spec: SweepSpec, todo: list[int], scheduler, workers: int | None,
              chunk_size: int | None) -> Iterator[tuple[list, Any]]:
    import contextlib

    from distributed import Client, as_completed

    with contextlib.ExitStack() as stack:
        if isinstance(scheduler, Client):
            client = scheduler
        elif scheduler:
            client = stack.enter_context(Client(scheduler))
        else:
            cluster = stack.enter_context(local_cluster(workers))
            client = stack.enter_context(Client(cluster))
        nthreads = max(1, sum(client.nthreads().values()))
        size = chunk_size or max(1, min(MAX_CHUNK, math.ceil(len(todo) / (4 * nthreads))))
        pending = iter(_chunks(todo, size))
        futures: dict = {}
        ac = as_completed()

        def submit(rows):
            fut = client.submit(run_chunk, spec.base, [(r, spec.overrides(r)) for r in rows], pure=False)
            futures[fut] = rows
            ac.add(fut)

        try:
            for rows in itertools.islice(pending, 2 * nthreads + 2):  # a bounded window in flight
                submit(rows)
            for fut in ac:
                rows = futures.pop(fut)
                try:
                    result = fut.result()
                except Exception as exc:  # the task itself failed (worker lost, ...): rows not run
                    result = exc
                yield rows, result
                nxt = next(pending, None)
                if nxt is not None:
                    submit(nxt)
        finally:
            if futures:
                client.cancel(list(futures))


def _choose_backend(n_todo: int, scheduler, workers):
    if scheduler:
        return "dask", None
    if workers is not None:
        if workers < 0:
            raise ValueError(f"--workers: value {workers} must be >= 0 (0: in-process)")
        return ("inprocess", None) if workers == 0 else ("dask", workers)
    cpus = os.cpu_count() or 1
    if n_todo > AUTO_DASK_ROWS and cpus > 1:
        return "dask", cpus
    return "inprocess", None


# --------------------------------------------------------------------------------------------
# The entry points
# --------------------------------------------------------------------------------------------
def sweep(spec, scheduler=None, workers: int | None = None, out=None, resume: bool = False,
          progress: Callable[[int, int], Any] | None = None, cap: int = MAX_SWEEP_ROWS,
          chunk_size: int | None = None, on_chunk: Callable[[list[dict]], Any] | None = None):
    """Run a sweep; return a pandas DataFrame, one row per scenario, sorted by ``row``.

    spec: a dict (the JSON spec), a path to a spec file, or a SweepSpec.
    scheduler: a Dask scheduler address ("tcp://host:8786") or a ``distributed.Client``.
    workers: 0 runs in-process; N >= 1 starts a ``LocalCluster`` of N single-threaded worker processes.
        With neither, sweeps of up to AUTO_DASK_ROWS rows run in-process, larger ones on a LocalCluster.
    out: ``.csv`` or ``.parquet`` path, written incrementally per chunk. An existing ``out`` is refused
        unless ``resume``; with ``resume`` its finished rows (ok or error) are kept and not re-run.
    progress: ``progress(done, total)`` after each chunk (in the calling thread); return False to stop
        early (the DataFrame then holds the rows finished so far).
    cap: the largest number of rows accepted.
    chunk_size: scenarios per chunk (default: ~1 % of the sweep in-process, ~1/4 per worker on Dask).
    on_chunk: ``on_chunk(records)`` with each finished chunk's row records (dicts keyed by column), in
        the calling thread, before ``progress`` (live views).

    ``df.attrs``: spec_hash, rows_total, rows_resumed, rows_run, rows_not_run (chunks whose Dask task
    failed or that were stopped; they are not written, so a resume runs them).
    """

    spec = load_spec(spec, cap=cap)
    if chunk_size is not None and (not isinstance(chunk_size, int) or chunk_size < 1):
        raise ValueError(f"chunk_size: value {chunk_size!r} must be an integer >= 1")
    sink, done = (None, {}) if out is None else _open_sink(out, spec, resume)
    done = {r: rec for r, rec in done.items() if 0 <= r < spec.n_rows}
    records: dict[int, dict] = dict(done)
    todo = [r for r in range(spec.n_rows) if r not in done]
    total = spec.n_rows
    not_run = 0
    stopped = False
    if progress is not None and progress(len(records), total) is False:
        stopped = True
    if todo and not stopped:
        backend, nworkers = _choose_backend(len(todo), scheduler, workers)
        runs = (_run_inprocess(spec, todo, chunk_size) if backend == "inprocess"
                else _run_dask(spec, todo, scheduler, nworkers, chunk_size))
        try:
            for rows, result in runs:
                if isinstance(result, BaseException):
                    not_run += len(rows)
                    warnings.warn(f"sweep: a chunk of {len(rows)} scenarios failed as a task and was not "
                                  f"written ({_error_text(result)}); rerun with resume to retry it",
                                  RuntimeWarning, stacklevel=2)
                    for r in rows:
                        records[r] = {"row": r, **{c: None for c in METRIC_COLUMNS}, "linear_valid": None,
                                      "deployment_duration_s": None, "status": "error",
                                      "error": "not run: the task failed: " + _error_text(result)}
                    continue
                for rec in result:
                    rec.update(spec.axis_columns(rec["row"]), spec_hash=spec.hash)
                if sink is not None:
                    sink.write(result)
                records.update((rec["row"], rec) for rec in result)
                if on_chunk is not None:
                    on_chunk(result)
                if progress is not None and progress(len(records), total) is False:
                    stopped = True
                    break
        finally:
            runs.close()
    df = _frame(spec, list(records.values()))
    df.attrs.update(spec_hash=spec.hash, rows_total=total, rows_resumed=len(done),
                    rows_run=len(records) - len(done) - not_run, rows_not_run=total - len(records) + not_run)
    return df


def _frame(spec: SweepSpec, records: list[dict]):
    import pandas as pd

    cols = spec.columns
    records = sorted(records, key=lambda r: r["row"])
    df = pd.DataFrame({c: [r.get(c) for r in records] for c in cols}, columns=cols)
    types = _column_types(spec)
    for c in cols:
        t = types[c]
        if t == "int":
            df[c] = df[c].astype("int64")
        elif t == "float":
            df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64")
        elif t == "bool":
            df[c] = df[c].astype("boolean")
        else:
            df[c] = df[c].astype(object)
    df.index = pd.RangeIndex(len(df)) if len(df) == 0 else pd.Index(df["row"].to_numpy(), dtype="int64")
    return df


def run_sweep_cli(args) -> int:
    """``wispsim sweep SPEC.json --out results.parquet|csv [--scheduler ADDR] [--workers N] [--resume]``.

    Exit status 0 when every row is finished (rows with status error included), 1 if some could not be
    run (task failures: rerun with --resume). Spec and option errors raise (the CLI prints one line, exit 2).
    """
    from tqdm import tqdm

    spec = load_spec(args.spec)
    if args.scheduler and args.workers is not None:
        raise ValueError("--scheduler and --workers: give one (an existing cluster, or a LocalCluster of N workers)")
    bar = None

    def progress(done, total):  # the bar appears once the output is open (errors before it print alone)
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, initial=done, unit="scenario", file=sys.stderr, desc="sweep",
                       dynamic_ncols=True, mininterval=0.2)
        bar.n = done
        bar.refresh()

    try:
        df = sweep(spec, scheduler=args.scheduler, workers=args.workers, out=args.out, resume=args.resume,
                   progress=progress)
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
            bar = None
        print(f"wispsim: interrupted; the finished rows are in {args.out}: rerun with --resume to continue",
              file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.close()
    a = df.attrs
    ok = int((df["status"] == "ok").sum())
    errors = len(df) - ok - a["rows_not_run"]
    line = (f"sweep {spec.hash}: {a['rows_total']} rows: {ok} ok, {errors} error"
            + ("" if errors == 1 else "s") + f" ({a['rows_resumed']} from the existing file, {a['rows_run']} run)")
    if ok:
        worst = df.loc[df["root_moment_ratio"].idxmax()]
        line += f"; max M/allowable {worst['root_moment_ratio']:.4g} at row {int(worst['row'])}"
    print(line + f" -> {args.out}")
    if a["rows_not_run"]:
        print(f"wispsim: {a['rows_not_run']} rows could not be run; rerun with --resume", file=sys.stderr)
        return 1
    return 0


def envelope_grid(df, x_field: str, y_field: str, column: str):
    """A 2-axis grid sweep as (xs, ys, Z) with Z[j, i] = column at (xs[i], ys[j]); NaN where missing/error."""
    xs = sorted(df[x_field].dropna().unique())
    ys = sorted(df[y_field].dropna().unique())
    ix = {v: i for i, v in enumerate(xs)}
    iy = {v: j for j, v in enumerate(ys)}
    Z = np.full((len(ys), len(xs)), np.nan)
    ok = df["status"] == "ok"
    for x, y, z in zip(df.loc[ok, x_field], df.loc[ok, y_field], df.loc[ok, column]):
        Z[iy[y], ix[x]] = z
    return np.asarray(xs, float), np.asarray(ys, float), Z


__all__ = ["sweep", "parse_spec", "load_spec", "SweepSpec", "Axis", "build_scenario", "run_chunk",
           "run_sweep_cli", "PSEUDO_FIELDS", "MAX_SWEEP_ROWS", "envelope_grid", "known_fields"]
