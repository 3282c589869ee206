"""The scenario schema and its one validator.

A scenario is plain data (JSON) in SI units. ``Scenario.from_dict`` is the only way to build
one: every field is type- and range-checked here, once, for the API, the CLI, the app (widgets,
URL parameters, uploads) and the sweeps. Errors name the field, the value and the allowed range.

The field table ``FIELDS`` drives the parser, the defaults, the docs (``docs/scenario.md`` is
generated from it by ``make docs``) and the app's widget ranges.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass
from typing import Any

from .boom import tube_second_moment

# Caps against overload: a request over a cap is refused, not queued.
MAX_LINKS = 600  # n* (largest number of free particles in any stage)
MAX_MODES = 16
MAX_SIM_TIME_S = 100_000.0
MAX_OUTPUT_POINTS = 200_000
MAX_RATE_RAD_S = 0.5  # ~29 deg/s; far beyond any spacecraft this model is meant for
MAX_LENGTH_M = 2_000.0
MAX_TABLE_ROWS = 10_000
MAX_JSON_BYTES = 2_000_000


class ScenarioError(ValueError):
    """Invalid scenario. ``errors`` is a list of ``(field, message)``; the first names the field."""

    def __init__(self, errors: list[tuple[str, str]]):
        self.errors = list(errors)
        super().__init__("; ".join(f"{f}: {m}" for f, m in self.errors))

    @property
    def field(self) -> str:
        return self.errors[0][0]

    def __reduce__(self):
        # rebuilt from its errors, not from its message: it crosses processes (Dask workers, the
        # dashboard's solver workers) as itself
        return ScenarioError, (self.errors,)


@dataclass(frozen=True)
class Field:
    kind: str  # "float", "int", "str", "choice", "vector3", "float_or_list", "table", "opt_float", "bool"
    default: Any
    unit: str = ""
    doc: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # value must be > lo rather than >= lo
    choices: tuple = ()


DEG = math.pi / 180.0

FIELDS: dict[str, dict[str, Field]] = {
    "": {
        "name": Field("str", "custom", doc="Short name of the scenario."),
        "description": Field("str", "", doc="Free text shown with the scenario."),
        "model": Field("choice", "linear", choices=("linear", "nonlinear", "continuum"),
                       doc="linear: the paper's modal model (Eqs. 8-32). nonlinear: exact chain kinematics. "
                           "continuum: the Euler-Bernoulli beam itself, nu assumed modes, no links "
                           "(docs/model.md, 'The continuous beam'; chain.link_length_m is not used)."),
        "initial_state": Field("choice", "rest_undeformed", choices=("rest_undeformed", "steady_spin"),
                               doc="rest_undeformed: straight and at rest in B. steady_spin: at rest in the "
                                   "static equilibrium of the first stage under the spin at t = 0."),
    },
    "boom": {
        "tube_outer_diameter_m": Field("float", 0.0635, "m", "WISP tube outer diameter.", 1e-4, 10.0, True),
        "tube_wall_m": Field("float", 0.00254, "m", "Tube wall thickness (less than half the diameter).", 1e-6, 5.0, True),
        "mass_per_length_kg_m": Field("float", 0.3644, "kg/m", "Linear mass density rho.", 1e-6, 1e4, True),
        "youngs_modulus_Pa": Field("float", 1.96491e11, "N/m^2", "Young's modulus E.", 1e3, 1e13, True),
        "EI_Nm2": Field("opt_float", None, "N m^2", "Bending stiffness for x (b1) deflections; null: E*I of the tube.", 1e-6, 1e12, True),
        "EJ_Nm2": Field("opt_float", None, "N m^2", "Bending stiffness for y (b2) deflections; null: same as EI.", 1e-6, 1e12, True),
        "allowable_root_moment_Nm": Field("float", 135.0, "N m", "Allowable root bending moment.", 0.0, 1e9, True),
    },
    "chain": {
        "link_length_m": Field("float", 5.0, "m", "Link length L of the substitute chain.", 0.01, 1000.0, True),
        "modes": Field("int", 4, "", "Number of modes nu (even; nu/2 per principal plane).", 2, MAX_MODES),
        "damping_ratio": Field("float_or_list", 0.05, "", "Modal damping zeta: one value, or one per mode "
                               "in the order x1, y1, x2, y2, ...", 0.0, 0.99),
        "exit_offset_m": Field("float", 0.0, "m", "Distance r from O to the exit point R on b3.", 0.0, 1000.0),
    },
    "spin": {
        "kind": Field("choice", "constant", choices=("constant", "spinup", "table"),
                      doc="constant: omega_rad_s for all t. spinup: Eq. 33 from 0 to omega_rad_s over rise_time_s. "
                          "table: cubic interpolation of table_omega_rad_s at table_t_s, held beyond the ends."),
        "omega_rad_s": Field("vector3", [DEG, 0.0, 0.0], "rad/s", "Angular velocity of B in b1, b2, b3 "
                             "(constant value, or the final value of a spin-up).", -MAX_RATE_RAD_S, MAX_RATE_RAD_S),
        "rise_time_s": Field("float", 300.0, "s", "Spin-up rise time (Eq. 33 uses 300 s).", 0.0, MAX_SIM_TIME_S, True),
        "table_t_s": Field("table", [], "s", "Times of the table rows (strictly increasing, at least 2)."),
        "table_omega_rad_s": Field("table", [], "rad/s", "One [w1, w2, w3] row per time."),
    },
    "deployment": {
        "operation": Field("choice", "extrude", choices=("extrude", "retract", "fixed"),
                           doc="extrude, retract, or hold a fixed length (initial_length_m)."),
        "initial_length_m": Field("float", 15.0, "m", "Outside length at t = 0.", 0.0, MAX_LENGTH_M, True),
        "final_length_m": Field("float", 150.0, "m", "Outside length at the end of deployment (ignored for fixed).", 0.0, MAX_LENGTH_M, True),
        "profile": Field("choice", "paper", choices=("paper", "smooth"),
                         doc="paper: Eqs. 34/35. smooth: speed v*sin^2(pi t/T), zero speed and acceleration at both ends."),
        "v_max_m_s": Field("float", 0.133, "m/s", "Paper profile: v_max.", 0.0, 100.0, True),
        "t_max_s": Field("float", 1500.0, "s", "Paper profile: T_max.", 0.0, MAX_SIM_TIME_S, True),
        "duration_s": Field("opt_float", None, "s", "Deployment duration. smooth: null means the paper's 1387 s. "
                            "paper: null uses v_max; a value fits v_max to it.", 0.0, MAX_SIM_TIME_S, True),
        "paper_offset_s": Field("opt_float", None, "s", "Paper profile: profile time at t = 0. null: the paper's "
                                "timing (extrusion = time reverse of the Eq. 35 retraction; retraction from 0).", 0.0, MAX_SIM_TIME_S),
        "hold_s": Field("float", 600.0, "s", "Time simulated after deployment ends (fixed: the whole run).", 0.0, MAX_SIM_TIME_S),
    },
    "output": {
        "dt_s": Field("float", 1.0, "s", "Output time step.", 1e-3, 1e4, True),
    },
}

SMOOTH_DEFAULT_DURATION_S = 1387.0


def _fmt_range(spec: Field) -> str:
    lo = "" if spec.lo is None else (f"> {spec.lo:g}" if spec.lo_open else f">= {spec.lo:g}")
    hi = "" if spec.hi is None else f"<= {spec.hi:g}"
    return " and ".join(p for p in (lo, hi) if p)


def _show(v) -> str:
    """repr of a user value, short (messages must not echo megabytes, nor fail on 5000-digit ints)."""
    try:
        text = repr(v)
    except ValueError:
        return "<an integer with thousands of digits>"
    return text if len(text) <= 60 else text[:57] + "..."


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _allowed(spec: Field) -> str:
    """The "(allowed ...)" clause of a message about ``spec``'s value; empty for a field without a range."""
    allowed, unit = _fmt_range(spec), f" {spec.unit}" if spec.unit else ""
    return f" (allowed {allowed}{unit})" if allowed else ""


def _check_number(path: str, v, spec: Field, errors, integer=False):
    if integer:
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if not isinstance(v, int) or isinstance(v, bool):
            errors.append((path, f"value {_show(v)} is not an integer{_allowed(spec)}"))
            return None
    elif not _is_number(v):
        errors.append((path, f"value {_show(v)} is not a number{_allowed(spec)}"))
        return None
    try:
        finite = math.isfinite(v)
    except OverflowError:  # an int beyond the float range
        errors.append((path, f"value {_show(v)} is out of range{_allowed(spec)}"))
        return None
    if not finite:
        errors.append((path, f"value {_show(v)} is not finite{_allowed(spec)}"))
        return None
    bad_lo = spec.lo is not None and (v <= spec.lo if spec.lo_open else v < spec.lo)
    bad_hi = spec.hi is not None and v > spec.hi
    if bad_lo or bad_hi:
        unit = f" {spec.unit}" if spec.unit else ""
        errors.append((path, f"value {_show(v)}{unit} is out of range{_allowed(spec)}"))
        return None
    return int(v) if integer else float(v)


def _parse_field(path: str, v, spec: Field, errors):
    k = spec.kind
    if k == "str":
        if not isinstance(v, str) or len(v) > 2000:
            errors.append((path, f"value {_show(v)} is not a string of at most 2000 characters"))
            return None
        return v
    if k == "choice":
        if v not in spec.choices:
            errors.append((path, f"value {_show(v)} is not one of {', '.join(spec.choices)}"))
            return None
        return v
    if k == "float":
        return _check_number(path, v, spec, errors)
    if k == "opt_float":
        return None if v is None else _check_number(path, v, spec, errors)
    if k == "int":
        return _check_number(path, v, spec, errors, integer=True)
    if k == "vector3":
        if not isinstance(v, (list, tuple)) or len(v) != 3:
            errors.append((path, f"value {_show(v)} is not a list of 3 numbers"))
            return None
        out = [_check_number(f"{path}[{i}]", c, spec, errors) for i, c in enumerate(v)]
        return None if any(c is None for c in out) else out
    if k == "float_or_list":
        if isinstance(v, (list, tuple)):
            if not 1 <= len(v) <= MAX_MODES:
                errors.append((path, f"list of length {len(v)} (allowed 1..{MAX_MODES})"))
                return None
            out = [_check_number(f"{path}[{i}]", c, spec, errors) for i, c in enumerate(v)]
            return None if any(c is None for c in out) else out
        return _check_number(path, v, spec, errors)
    if k == "table":
        if not isinstance(v, (list, tuple)) or len(v) > MAX_TABLE_ROWS:
            errors.append((path, f"{len(v)} rows, over the cap of {MAX_TABLE_ROWS}" if isinstance(v, (list, tuple))
                           else f"value {_show(v)} is not a list of rows (allowed at most {MAX_TABLE_ROWS})"))
            return None
        return list(v)
    raise AssertionError(k)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Build with ``Scenario.from_dict`` / ``from_json``; never mutated."""

    data: dict

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def defaults(cls) -> dict:
        out: dict = {}
        for section, fields in FIELDS.items():
            target = out if section == "" else out.setdefault(section, {})
            for name, spec in fields.items():
                target[name] = copy.deepcopy(spec.default)
        return out

    @classmethod
    def from_dict(cls, raw: Any) -> "Scenario":
        """Validate ``raw`` (missing fields take their defaults) and return a Scenario."""
        if not isinstance(raw, dict):
            raise ScenarioError([("(scenario)", f"expected a JSON object, got {type(raw).__name__}")])
        errors: list[tuple[str, str]] = []
        out = cls.defaults()
        for key in raw:
            if key == "" or (key not in FIELDS[""] and key not in FIELDS):
                errors.append((str(key) or "(scenario)", f"unknown field {_show(key)} (known: {', '.join(list(FIELDS[''])+[s for s in FIELDS if s])})"))
        for section, fields in FIELDS.items():
            if section == "":
                src, dst, prefix = raw, out, ""
            else:
                src = raw.get(section, {})
                if not isinstance(src, dict):
                    errors.append((section, f"expected an object, got {type(src).__name__}"))
                    continue
                dst, prefix = out[section], section + "."
                for key in src:
                    if key not in fields:
                        errors.append((prefix + str(key), f"unknown field (known: {', '.join(fields)})"))
            for name, spec in fields.items():
                if name in src:
                    value = _parse_field(prefix + name, src[name], spec, errors)
                    if value is not None or spec.kind == "opt_float":
                        dst[name] = value
        if not errors:
            _cross_field_rules(out, errors)
        if errors:
            raise ScenarioError(errors)
        return cls(out)

    @classmethod
    def from_json(cls, text: str | bytes) -> "Scenario":
        if isinstance(text, bytes):
            if len(text) > MAX_JSON_BYTES:
                raise ScenarioError([("(file)", f"{len(text)} bytes is over the {MAX_JSON_BYTES}-byte limit")])
            try:
                text = text.decode("utf-8")
            except UnicodeDecodeError:
                raise ScenarioError([("(file)", "not UTF-8 text; a scenario is a JSON file")]) from None
        if len(text) > MAX_JSON_BYTES:
            raise ScenarioError([("(file)", f"{len(text)} characters is over the {MAX_JSON_BYTES} limit")])
        try:
            raw = json.loads(text, parse_constant=_reject_constant)
        except (json.JSONDecodeError, ValueError, RecursionError) as exc:
            raise ScenarioError([("(file)", f"not valid JSON: {exc}")]) from None
        return cls.from_dict(raw)

    def to_dict(self) -> dict:
        return copy.deepcopy(self.data)

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.data, indent=indent, allow_nan=False)

    def with_overrides(self, overrides: dict[str, Any]) -> "Scenario":
        """A new validated scenario with dotted-name overrides, e.g. {"deployment.v_max_m_s": 0.2}.

        The overridden fields are checked as ``from_dict`` checks them (same messages, in its
        order), then the cross-field rules; the other fields are valid already (a sweep builds each
        row this way, 4x faster than validating the whole scenario again)."""
        errors = [(dotted, f"unknown field (known: {', '.join(_BY_NAME)})")
                  for dotted in overrides if field_spec(dotted) is None]
        if errors:
            raise ScenarioError(errors)
        out = _copy_data(self.data)
        for dotted in sorted(overrides, key=lambda d: _BY_NAME[d][0]):  # from_dict's order
            _, section, name, spec = _BY_NAME[dotted]
            value = _parse_field(dotted, _copy_data(overrides[dotted]), spec, errors)
            if value is not None or spec.kind == "opt_float":
                (out[section] if section else out)[name] = value
        if not errors:
            _cross_field_rules(out, errors)
        if errors:
            raise ScenarioError(errors)
        return Scenario(out)

    def get(self, dotted: str):
        node: Any = self.data
        for part in dotted.split("."):
            node = node[part]
        return node

    # --- derived quantities used by the solver ------------------------------------------------
    @property
    def boom(self) -> dict:
        return self.data["boom"]

    @property
    def chain(self) -> dict:
        return self.data["chain"]

    @property
    def spin(self) -> dict:
        return self.data["spin"]

    @property
    def deployment(self) -> dict:
        return self.data["deployment"]

    @property
    def bending_stiffness(self) -> tuple[float, float]:
        """(EI, EJ) in N m^2: given directly, or E times the tube's second moment of area."""
        b = self.boom
        ei = b["EI_Nm2"]
        if ei is None:
            ei = b["youngs_modulus_Pa"] * tube_second_moment(b["tube_outer_diameter_m"], b["tube_wall_m"])
        ej = b["EJ_Nm2"] if b["EJ_Nm2"] is not None else ei
        return float(ei), float(ej)

    @property
    def damping(self) -> list[float]:
        z = self.chain["damping_ratio"]
        return list(z) if isinstance(z, list) else [z] * self.chain["modes"]

    def __hash__(self):
        return hash(self.to_json(indent=None))

    def __eq__(self, other):
        return isinstance(other, Scenario) and self.data == other.data


#: dotted JSON name -> (position in FIELDS, section, name, Field)
_BY_NAME = {f"{section}.{name}" if section else name: (i, section, name, spec)
            for i, (section, name, spec) in enumerate((sec, n, f) for sec, fs in FIELDS.items() for n, f in fs.items())}


def field_spec(dotted: str) -> Field | None:
    """The Field of a dotted JSON name ("deployment.duration_s", "model"), or None if there is none."""
    entry = _BY_NAME.get(dotted) if isinstance(dotted, str) else None
    return None if entry is None else entry[3]


def dotted_names() -> list[str]:
    """Every field's dotted JSON name, in FIELDS order."""
    return list(_BY_NAME)


def _copy_data(v):
    """A copy of JSON-like data: dicts and lists copied, the rest shared (scalars); 4x faster than deepcopy."""
    if isinstance(v, dict):
        return {k: _copy_data(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_copy_data(x) for x in v]
    return v


def _reject_constant(name):
    raise ValueError(f"{name} is not a finite number")


def _cross_field_rules(s: dict, errors: list) -> None:
    """Rules that involve more than one field. Imports kept local: deployment imports scenario."""
    from .deployment import DeploymentError, plan

    boom, chain, spin, dep = s["boom"], s["chain"], s["spin"], s["deployment"]
    if boom["tube_wall_m"] * 2 >= boom["tube_outer_diameter_m"] and boom["EI_Nm2"] is None:
        errors.append(("boom.tube_wall_m", f"value {boom['tube_wall_m']} m must be less than half of "
                       f"boom.tube_outer_diameter_m = {boom['tube_outer_diameter_m']} m"))
    if chain["modes"] % 2:
        errors.append(("chain.modes", f"value {chain['modes']} must be even (nu/2 modes per principal plane; "
                       f"allowed 2, 4, ..., {MAX_MODES})"))
    if isinstance(chain["damping_ratio"], list) and len(chain["damping_ratio"]) != chain["modes"]:
        errors.append(("chain.damping_ratio", f"list of {len(chain['damping_ratio'])} values; "
                       f"need one value or chain.modes = {chain['modes']} values"))
    if spin["kind"] == "table" or spin["table_t_s"] or spin["table_omega_rad_s"]:
        _check_spin_table(spin, errors)  # stored tables are checked even when unused: nothing invalid is kept
    if errors:
        return
    beam = s["model"] == "continuum"  # no links: the chain's link-length and mode-count rules do not apply
    try:
        p = plan(dep, None if beam else chain["link_length_m"])
    except DeploymentError as exc:
        errors.append((exc.field, str(exc)))
        return
    if not beam and p.n_max > MAX_LINKS:
        errors.append(("chain.link_length_m", f"value {chain['link_length_m']} m needs {p.n_max} links at "
                       f"{p.max_length:g} m (allowed at most {MAX_LINKS}); use a longer link"))
    if not beam and chain["modes"] > 2 * p.n_min:
        errors.append(("chain.modes", f"value {chain['modes']} is more than the {2 * p.n_min} modes the chain has "
                       f"at its shortest stage (n = {p.n_min} links at {p.min_length:g} m with L = "
                       f"{chain['link_length_m']:g} m); allowed 2..{2 * p.n_min}"))
    total = p.t_end + dep["hold_s"]
    if total < s["output"]["dt_s"]:
        errors.append(("deployment.hold_s", f"the run lasts {total:g} s, less than one output step "
                       f"(output.dt_s = {s['output']['dt_s']:g} s): give a longer hold time"))
    if total > MAX_SIM_TIME_S:
        errors.append(("deployment.hold_s", f"simulated time {total:g} s is over the {MAX_SIM_TIME_S:g} s cap"))
    points = total / s["output"]["dt_s"]
    if points > MAX_OUTPUT_POINTS:
        errors.append(("output.dt_s", f"value {s['output']['dt_s']} s gives {points:.0f} output points "
                       f"(allowed at most {MAX_OUTPUT_POINTS}); use a larger step"))


def _check_spin_table(spin: dict, errors: list) -> None:
    t, w = spin["table_t_s"], spin["table_omega_rad_s"]
    if len(t) < 2 or len(t) != len(w):
        errors.append(("spin.table_t_s", f"need at least 2 rows and as many omega rows as times "
                       f"(got {len(t)} times, {len(w)} rows)"))
        return
    time_spec = Field("float", 0, "s", lo=-MAX_SIM_TIME_S, hi=MAX_SIM_TIME_S)
    rate_spec = FIELDS["spin"]["omega_rad_s"]
    for i, ti in enumerate(t):
        if _check_number(f"spin.table_t_s[{i}]", ti, time_spec, errors) is None:
            return
        if i and not ti > t[i - 1]:
            errors.append((f"spin.table_t_s[{i}]", f"value {ti} is not greater than the previous time {t[i-1]}"))
            return
    for i, row in enumerate(w):
        if _parse_field(f"spin.table_omega_rad_s[{i}]", row, rate_spec, errors) is None:
            return


def scenario_docs_markdown() -> str:
    """The field reference (docs/scenario.md), generated from FIELDS."""
    lines = ["# Scenario fields", "",
             "Generated by `make docs` from `wispsim/scenario.py` (the one validator).",
             "All values are SI. Missing fields take their defaults; unknown fields are errors.", "",
             "| field | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
    for section, fields in FIELDS.items():
        for name, spec in fields.items():
            dotted = f"{section}.{name}" if section else name
            allowed = " / ".join(spec.choices) if spec.choices else _fmt_range(spec)
            lines.append(f"| `{dotted}` | {spec.unit} | `{json.dumps(spec.default)}` | {allowed} | {spec.doc} |")
    lines += ["", "Cross-field rules: see `_cross_field_rules` (final length reachable with the chosen "
              "profile; for the chains only: modes <= 2 n at the shortest stage, L <= initial length, cap on links; "
              "caps on time and "
              f"output points: n* <= {MAX_LINKS}, time <= {MAX_SIM_TIME_S:g} s, points <= {MAX_OUTPUT_POINTS})."]
    return "\n".join(lines) + "\n"
