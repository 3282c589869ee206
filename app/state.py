"""The dashboard's state: widget values (UI units), the scenario they describe, the run, its result.

A ``param.Parameterized`` that does not import panel, so it is unit-tested without a browser
(tests/test_app_state.py). No physics here: scenarios are built and validated by
``wispsim.Scenario`` (the one validator) and run by ``wispsim.simulate_stream``.

Units: the scenario JSON is SI (rad/s, Pa); the UI shows deg/s and GPa. The conversion happens only
in ``UI_FIELDS`` below. A field the user did not touch keeps the exact value of the loaded scenario
(so a preset or an uploaded file round-trips bit for bit: no rad -> deg -> rad rounding).

Runs: ``request_run()`` schedules ``run()`` on the event loop (``param``'s async executor, which
Panel points at the server's loop). ``run()`` validates synchronously, then advances the solver
until a window is due in the views, in a worker process of the server (``use_solver_processes``,
solver_pool.py) or else a worker thread (``asyncio.to_thread``); a generation counter drops the
windows and results of runs that a newer request has superseded.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
import math
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

import numpy as np
import param

import wispsim
from wispsim import Scenario, ScenarioError
from wispsim.scenario import FIELDS, SMOOTH_DEFAULT_DURATION_S

log = logging.getLogger("wispsim.app")

DEG_PER_RAD = 180.0 / math.pi
MAX_UPLOAD_BYTES = 1_000_000
MAX_URL_CHARS = 20_000
MAX_PINS = 4
STREAM_CHUNK_POINTS = 300
# Windows are pushed to the browser at most this often while a run streams (fast runs: one push).
STREAM_PUSH_INTERVAL_S = 0.15

from wispsim import concat_results, simulate_stream
from solver_pool import SolverProcesses


@dataclass(frozen=True)
class UIField:
    """One widget-backed parameter: the scenario field it edits and the UI unit conversion."""

    pname: str
    dotted: str
    index: int | None = None  # component of a vector3 field
    factor: float = 1.0  # UI value = SI value * factor
    label: str = ""
    unit: str = ""  # UI unit

    @property
    def spec(self):
        section, _, name = self.dotted.rpartition(".")
        return FIELDS[section][name]

    def to_ui(self, si):
        if si is None:
            return None
        if isinstance(si, list):  # damping list: show the first value
            si = si[0]
        if self.spec.kind == "int":
            return int(si)
        if self.spec.kind in ("choice", "str"):
            return si
        return float(si) * self.factor

    def to_si(self, ui):
        if ui is None or self.spec.kind in ("choice", "str", "int"):
            return ui
        return float(ui) / self.factor

    def bounds_ui(self):
        """(lo, hi) in UI units from the core's field table (None where open)."""
        s = self.spec
        lo = None if s.lo is None else s.lo * self.factor
        hi = None if s.hi is None else s.hi * self.factor
        return lo, hi


UI_FIELDS: list[UIField] = [
    UIField("model", "model", label="Model"),
    UIField("spin_kind", "spin.kind", label="Spin"),
    UIField("omega1_deg_s", "spin.omega_rad_s", 0, DEG_PER_RAD, "ω₁", "deg/s"),
    UIField("omega2_deg_s", "spin.omega_rad_s", 1, DEG_PER_RAD, "ω₂", "deg/s"),
    UIField("omega3_deg_s", "spin.omega_rad_s", 2, DEG_PER_RAD, "ω₃", "deg/s"),
    UIField("rise_time_s", "spin.rise_time_s", label="Spin-up rise time", unit="s"),
    UIField("operation", "deployment.operation", label="Operation"),
    UIField("initial_length_m", "deployment.initial_length_m", label="Initial length", unit="m"),
    UIField("final_length_m", "deployment.final_length_m", label="Final length", unit="m"),
    UIField("profile", "deployment.profile", label="Profile"),
    UIField("v_max_m_s", "deployment.v_max_m_s", label="v_max", unit="m/s"),
    UIField("t_max_s", "deployment.t_max_s", label="T_max", unit="s"),
    UIField("hold_s", "deployment.hold_s", label="Hold after deployment", unit="s"),
    UIField("modes", "chain.modes", label="ν (modes)"),
    UIField("damping_ratio", "chain.damping_ratio", label="ζ (damping ratio)"),
    UIField("link_length_m", "chain.link_length_m", label="Link length L", unit="m"),
    UIField("exit_offset_m", "chain.exit_offset_m", label="Exit offset r", unit="m"),
    UIField("dt_s", "output.dt_s", label="Output step", unit="s"),
    UIField("initial_state", "initial_state", label="Initial state"),
    UIField("tube_outer_diameter_m", "boom.tube_outer_diameter_m", label="Tube outer diameter", unit="m"),
    UIField("tube_wall_m", "boom.tube_wall_m", label="Tube wall", unit="m"),
    UIField("mass_per_length_kg_m", "boom.mass_per_length_kg_m", label="Mass per length ρ", unit="kg/m"),
    UIField("youngs_modulus_GPa", "boom.youngs_modulus_Pa", factor=1e-9, label="Young's modulus E", unit="GPa"),
    UIField("EI_Nm2", "boom.EI_Nm2", label="EI (blank: E·I of tube)", unit="N·m²"),
    UIField("EJ_Nm2", "boom.EJ_Nm2", label="EJ (blank: = EI)", unit="N·m²"),
    UIField("allowable_root_moment_Nm", "boom.allowable_root_moment_Nm", label="Allowable root moment", unit="N·m"),
]
UI_BY_NAME = {f.pname: f for f in UI_FIELDS}
# The deployment duration is edited by a (fit_duration, duration_s) pair, interpreted with the profile.
DURATION_PARAMS = ("fit_duration", "duration_s", "profile")
SCENARIO_PARAMS = tuple(f.pname for f in UI_FIELDS) + ("fit_duration", "duration_s")

LABELS = {f.pname: (f"{f.label} ({f.unit})" if f.unit else f.label) for f in UI_FIELDS}
LABELS["duration_s"] = "Deployment duration (s)"
LABELS["fit_duration"] = "Fit v_max to a target duration"

PRESET_NAMES = tuple(wispsim.PRESETS)
# the page has no table editor: a spin table comes in a scenario file
TABLE_HINT = (" — a spin table comes from a scenario file: upload (Files) a JSON whose spin has table_t_s "
              "and table_omega_rad_s (docs/scenario.md)")


def field_to_param(field: str) -> str:
    """The parameter (widget) an error on scenario field ``field`` belongs to; "general" if none."""
    base = field.split("[")[0]
    if base == "spin.omega_rad_s":
        try:
            return f"omega{int(field.split('[')[1].rstrip(']')) + 1}_deg_s"
        except (IndexError, ValueError):
            return "omega1_deg_s"
    if base == "deployment.duration_s":
        return "duration_s"
    if base in ("spin.table_t_s", "spin.table_omega_rad_s"):
        return "spin_kind"
    if base == "chain.damping_ratio":
        return "damping_ratio"
    for f in UI_FIELDS:
        if f.dotted == base:
            return f.pname
    return "general"


def _diff(base, new):
    """Nested dict of the leaves of ``new`` that differ from ``base`` (lists compared whole)."""
    out = {}
    for k, v in new.items():
        b = base.get(k, object()) if isinstance(base, dict) else object()
        if isinstance(v, dict) and isinstance(b, dict):
            sub = _diff(b, v)
            if sub:
                out[k] = sub
        elif v != b:
            out[k] = v
    return out


def _dotted(tree: dict, prefix: str = "") -> list[str]:
    """The dotted paths of the leaves of a nested dict."""
    out = []
    for k, v in tree.items():
        out += _dotted(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k}"]
    return out


def _edit_note(preset: str, base: dict, raw: dict) -> str:
    """The description of preset ``preset`` (scenario dict ``base``) edited into ``raw``: the fields
    changed, then the preset's own description; "" if only the name or description differ."""
    changed = [f for f in _dotted(_diff(base, raw)) if f not in ("name", "description")]
    if not changed:
        return ""
    return f"{preset} with {', '.join(changed)} changed. The preset: {base.get('description', '')}"


def _merge(base: dict, over: dict) -> dict:
    """``base`` with ``over`` laid on top (nested); unknown keys are kept so the validator names them."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def _reject_constant(name):
    raise ValueError(f"{name} is not a finite number")


_preset_results: dict[str, wispsim.Result] = {}  # a paper preset as shipped (JSON) -> its result
_preset_keys: set[str] = set()


def stream(scenario: Scenario, chunk_points: int = STREAM_CHUNK_POINTS):
    """(progress, partial Result) windows of one run, as the linear solver advances (the
    nonlinear model, which uploaded scenarios may ask for, arrives as one window).

    A paper preset as shipped is solved once per server process and then answered from memory in
    one window: the solver is deterministic, and every page opens on one. Results are shared
    between sessions, so nothing may write into their arrays."""
    key = scenario.to_json()
    if key in _preset_results:
        return _replay(_preset_results[key])
    it = simulate_stream(scenario, chunk_points=chunk_points)
    return _recorded(key, it) if _is_preset(key) else it


def _is_preset(key: str) -> bool:
    if not _preset_keys:
        _preset_keys.update(wispsim.preset(name).to_json() for name in PRESET_NAMES)
    return key in _preset_keys


_solver: SolverProcesses | None = None


def use_solver_processes(n: int) -> None:
    """Runs requested from the event loop (``AppState.run``) solve in ``n`` worker processes
    (solver_pool.py), started now; 0: in this process's threads (tests, scripts)."""
    global _solver
    if _solver is not None:
        _solver.shutdown()
    _solver = SolverProcesses(n) if n > 0 else None


def _remote_run(scenario: Scenario):
    """The run of ``scenario`` in a solver process, or None where it runs here: no processes (or
    none started yet), or a paper preset (answered from memory, or recorded by ``stream`` the
    first time)."""
    if _solver is None:
        return None
    key = scenario.to_json()
    if key in _preset_results or _is_preset(key):
        return None
    return _solver.run(key, STREAM_PUSH_INTERVAL_S, STREAM_CHUNK_POINTS)


def _replay(result):
    yield 1.0, result


def _recorded(key, it):
    parts = []
    for progress, part in it:
        parts.append(part)
        yield progress, part
    _preset_results[key] = concat_results(parts) if len(parts) > 1 else parts[0]


async def _no_wait():
    pass


def _shown_bound(x: float, upper: bool, closed: bool) -> str:
    """Bound ``x`` to 6 significant digits; a closed one rounded inwards, so that the value shown
    is itself allowed (0.5 rad/s is 28.64789 deg/s: "<= 28.6479" would refuse 28.6479)."""
    text = f"{x:.6g}"
    if closed and x and (float(text) > x if upper else float(text) < x):
        step = 10.0 ** (math.floor(math.log10(abs(x))) - 5)
        text = f"{x - step if upper else x + step:.6g}"
    return text


def describe_error(exc: ScenarioError) -> str:
    return "; ".join(f"{f}: {m}" for f, m in exc.errors)


class _RunBuffer:
    """Windows of one run: all of them, and those not yet pushed to the views."""

    def __init__(self):
        self.parts, self.pending, self.progress = [], [], 0.0
        self.last_push = time.perf_counter()

    def add(self, progress, part):
        self.parts.append(part)
        self.pending.append(part)
        self.progress = progress

    def due(self) -> bool:
        return time.perf_counter() - self.last_push >= STREAM_PUSH_INTERVAL_S

    def take(self):
        out = concat_results(self.pending) if len(self.pending) > 1 else self.pending[0]
        self.pending, self.last_push = [], time.perf_counter()
        return out


_runs_in_flight = 0  # this process's runs (all sessions) being computed or published


def runs_in_flight() -> int:
    """How many of the server process's runs are under way: parts of a page that can wait give
    them the event loop first (main.py)."""
    return _runs_in_flight


_nonlinear_pool: ProcessPoolExecutor | None = None


def nonlinear_pool() -> ProcessPoolExecutor:
    """Worker processes for the nonlinear check, shared by the server's sessions.

    A process, not a thread: the nonlinear model steps in Python and holds the GIL most of the
    time, so in a thread a few seconds of it slowed every other session's slider moves ~4x
    (benchmarks/bench_dashboard.py). Spawned, since forking a threaded server is unsafe.
    """
    global _nonlinear_pool
    if _nonlinear_pool is None:
        _nonlinear_pool = ProcessPoolExecutor(max_workers=max(1, (os.cpu_count() or 2) // 2),
                                              mp_context=multiprocessing.get_context("spawn"))
    return _nonlinear_pool


def discard_nonlinear_pool() -> None:
    """Forget a broken pool (a worker died); the next check starts a new one."""
    global _nonlinear_pool
    _nonlinear_pool = None


class AppState(param.Parameterized):
    """Per-session state. Every browser session builds its own instance."""

    # ---- scenario, in UI units (bounds come from the core's FIELDS via the widgets) ------------
    preset = param.Selector(default="fig1", objects=list(PRESET_NAMES) + ["custom"],
                            doc="The preset the scenario started from (custom: uploaded / library / URL).")
    model = param.Selector(default="linear", objects=["linear", "continuum", "nonlinear"],
                           doc="linear: the paper's chain; continuum: the continuous beam (docs/model.md).")
    spin_kind = param.Selector(default="constant", objects=["constant", "spinup", "table"])
    omega1_deg_s = param.Number(default=1.0)
    omega2_deg_s = param.Number(default=0.0)
    omega3_deg_s = param.Number(default=0.0)
    rise_time_s = param.Number(default=300.0)
    operation = param.Selector(default="extrude", objects=["extrude", "retract", "fixed"])
    initial_length_m = param.Number(default=15.0)
    final_length_m = param.Number(default=150.0)
    profile = param.Selector(default="paper", objects=["paper", "smooth"])
    v_max_m_s = param.Number(default=0.133)
    t_max_s = param.Number(default=1500.0)
    fit_duration = param.Boolean(default=False)
    duration_s = param.Number(default=SMOOTH_DEFAULT_DURATION_S)
    hold_s = param.Number(default=600.0)
    modes = param.Integer(default=4)
    damping_ratio = param.Number(default=0.05)
    link_length_m = param.Number(default=5.0)
    exit_offset_m = param.Number(default=0.0)
    dt_s = param.Number(default=1.0)
    initial_state = param.Selector(default="rest_undeformed", objects=["rest_undeformed", "steady_spin"])
    tube_outer_diameter_m = param.Number(default=0.0635)
    tube_wall_m = param.Number(default=0.00254)
    mass_per_length_kg_m = param.Number(default=0.3644)
    youngs_modulus_GPa = param.Number(default=196.491)
    EI_Nm2 = param.Number(default=None, allow_None=True)
    EJ_Nm2 = param.Number(default=None, allow_None=True)
    allowable_root_moment_Nm = param.Number(default=135.0)

    # ---- run state / outputs -----------------------------------------------------------------
    scenario = param.ClassSelector(class_=Scenario, default=None, doc="Scenario of the shown result.")
    result = param.ClassSelector(class_=wispsim.Result, default=None, doc="Last good complete result.")
    started = param.Parameter(default=None, doc="(generation, scenario) when a run starts streaming.")
    chunk = param.Parameter(default=None, doc="(generation, partial Result, progress) per streamed window.")
    running = param.Boolean(default=False)
    progress = param.Number(default=0.0, bounds=(0.0, 1.0))
    generation = param.Integer(default=0)
    errors = param.Dict(default={}, doc="parameter name (or 'general') -> message, from the validator.")
    message = param.String(default="", doc="Banner text (bad URL, bad upload, failed run, ...).")
    message_kind = param.Selector(default="info", objects=["info", "success", "warning", "danger"])
    damping_note = param.String(default="")
    nonlinear_result = param.ClassSelector(class_=wispsim.Result, default=None)
    nonlinear_message = param.String(default="")
    nonlinear_running = param.Boolean(default=False)
    overlay_beam = param.Boolean(default=False, doc="Overlay the continuous beam on a chain run's plots.")
    beam_result = param.ClassSelector(class_=wispsim.Result, default=None,
                                      doc="The continuous beam on the shown chain run's scenario (overlay).")
    pinned = param.List(default=[], doc="Pinned runs: dicts with label and arrays t, M, tip_x, tip_y, length.")
    cursor = param.Integer(default=0, doc="Output index shown by the 3D view and the time cursor.")
    exaggeration = param.Number(default=10.0, bounds=(1.0, 1000.0))
    last_latency_s = param.Number(default=0.0, doc="Request-to-result wall time of the last run.")

    def __init__(self, **params):
        super().__init__(**params)
        # wraps each publication of a run's start, windows and end: the UI sets Panel's hold, so the
        # changes they make in the views go to the browser as one message (each message costs the
        # server a walk over every model of the page)
        self.publish = contextlib.nullcontext
        # awaited before each publication from a coroutine: the UI holds them while a part of the
        # session's page is being built in a worker thread (main.py), which no other change to the
        # session's document may meet
        self.ready = _no_wait
        self.runs_in_flight = 0  # this session's runs being computed or published (``run``)
        self._suspend = 0
        self._base: dict = Scenario.from_dict(wispsim.PRESETS["fig1"]).to_dict()
        self._loaded_ui: dict = {}
        self.load_scenario(wispsim.preset("fig1"), preset="fig1", run=False)
        self.param.watch(self._on_widget_change, list(SCENARIO_PARAMS))
        self.param.watch(self._on_preset, ["preset"])
        self.param.watch(lambda e: param.parameterized.async_executor(self.update_beam), ["overlay_beam"])

    # ---- loading -----------------------------------------------------------------------------
    def _ui_values(self, scn: Scenario) -> dict:
        vals = {}
        for f in UI_FIELDS:
            v = scn.get(f.dotted)
            vals[f.pname] = f.to_ui(v[f.index] if f.index is not None else v)
        dur = scn.get("deployment.duration_s")
        vals["fit_duration"] = dur is not None and scn.get("deployment.profile") == "paper"
        vals["duration_s"] = SMOOTH_DEFAULT_DURATION_S if dur is None else float(dur)
        return vals

    def load_scenario(self, scn: Scenario, preset: str = "custom", run: bool = True, message: str = ""):
        """Show ``scn`` in the widgets (no half-applied state: ``scn`` is already validated)."""
        vals = self._ui_values(scn)
        self._suspend += 1
        try:
            self._base = scn.to_dict()
            self._loaded_ui = dict(vals)
            z = scn.get("chain.damping_ratio")
            note = (f"ζ per mode from the file: {z}; editing ζ sets one value for all modes"
                    if isinstance(z, list) else "")
            self.param.update(preset=preset, errors={}, damping_note=note, **vals)
        finally:
            self._suspend -= 1
        self.message, self.message_kind = (message, "info") if message else ("", "info")
        if run:
            self.request_run()

    def load_preset(self, name: str, run: bool = True):
        self.load_scenario(wispsim.preset(name), preset=name, run=run)

    def _on_preset(self, event):
        if self._suspend or event.new == "custom":
            return
        self.load_preset(event.new)

    def _on_widget_change(self, *events):
        if self._suspend:
            return
        self.request_run()

    # ---- the scenario the widgets describe ---------------------------------------------------
    def _changed(self, pname) -> bool:
        return getattr(self, pname) != self._loaded_ui.get(pname)

    def build_raw(self) -> dict:
        """The loaded scenario with the fields the user changed laid on top (SI units)."""
        raw = json.loads(json.dumps(self._base))
        for f in UI_FIELDS:
            if not self._changed(f.pname):
                continue
            value = f.to_si(getattr(self, f.pname))
            section, _, name = f.dotted.rpartition(".")
            target = raw if section == "" else raw[section]
            if f.index is not None:
                vec = list(target[name])
                vec[f.index] = value
                target[name] = vec
            else:
                target[name] = value
        if any(self._changed(p) for p in DURATION_PARAMS):
            raw["deployment"]["duration_s"] = (float(self.duration_s)
                                               if (self.fit_duration or self.profile == "smooth") else None)
        return raw

    def current_scenario(self) -> Scenario:
        """Validate the widget values with the core's validator (raises ScenarioError)."""
        raw = self.build_raw()
        if self.preset != "custom":
            base = Scenario.from_dict(wispsim.PRESETS[self.preset]).to_dict()
            note = _edit_note(self.preset, base, raw)
            # the user edited a preset: keep the name and description honest on the page, in exports
            # and the library (the preset's "spin 1 deg/s" stayed under a run at 3 deg/s)
            if note and raw.get("name") == self.preset:
                raw["name"] = f"{self.preset}-modified"
            if note and raw.get("description") == base.get("description"):
                raw["description"] = note
        return Scenario.from_dict(raw)

    def _in_ui_units(self, field: str, pname: str) -> str:
        """For an error on a field the widget shows in other units (deg/s, GPa): the value and the
        allowed range as typed, so that nobody converts rad/s back to deg/s to see what to type."""
        f = UI_BY_NAME.get(pname)
        if f is None or f.factor == 1.0 or f.dotted != field.split("[")[0]:
            return ""
        lo, hi = f.bounds_ui()
        allowed = " and ".join(([] if lo is None else [f"{'>' if f.spec.lo_open else '>='} "
                                                       f"{_shown_bound(lo, False, not f.spec.lo_open)}"])
                               + ([] if hi is None else [f"<= {_shown_bound(hi, True, True)}"]))
        return f" — as entered: {f.label} = {getattr(self, pname):.6g} {f.unit} (allowed {allowed} {f.unit})"

    def _set_errors(self, exc: ScenarioError):
        errs: dict[str, str] = {}
        texts = []
        for field, msg in exc.errors:
            key = field_to_param(field)
            hint = (TABLE_HINT if field.split("[")[0] in ("spin.table_t_s", "spin.table_omega_rad_s")
                    and not self._base["spin"].get("table_t_s") else "")
            texts.append(text := f"{field}: {msg}{self._in_ui_units(field, key)}{hint}")
            errs[key] = errs[key] + "; " + text if key in errs else text
        self.errors = errs
        self.message = "Invalid input — " + "; ".join(texts) + ". The previous result is still shown."
        self.message_kind = "danger"

    # ---- running -----------------------------------------------------------------------------
    def request_run(self):
        """Schedule a run of the current widget values on the event loop (or run it now if none)."""
        self._requested_at = time.perf_counter()
        self.runs_in_flight += 1  # from now: the page's parts that can wait give it the loop first
        param.parameterized.async_executor(functools.partial(self.run, requested=True))

    def run_sync(self):
        """Run now, blocking (the first page and tests); the same steps as ``run`` without the thread."""
        self._requested_at = time.perf_counter()
        begun = self._begin()
        if begun is None:
            return
        gen, scn = begun
        run = _RunBuffer()
        try:
            for item in stream(scn):
                run.add(*item)
            self._finish(gen, scn, run)
        except Exception as exc:  # noqa: BLE001 - reported in the banner, session keeps working
            self._fail(gen, exc)
            return
        self._publish_beam(gen, self._beam_run(scn) if self._beam_wanted(scn) else None)

    async def run(self, requested: bool = False):
        """Validate, then stream the solver's windows from a worker process (or thread); drop
        superseded runs. ``requested``: scheduled by ``request_run``, which counted it already."""
        global _runs_in_flight
        _runs_in_flight += 1
        if not requested:
            self.runs_in_flight += 1
        try:
            await self._run()
        finally:
            _runs_in_flight -= 1
            self.runs_in_flight -= 1

    @contextlib.asynccontextmanager
    async def _publishing(self):
        await self.ready()
        with self.publish():
            yield

    async def _run(self):
        async with self._publishing():
            begun = self._begin()
        if begun is None:
            return
        gen, scn = begun
        remote = _remote_run(scn)
        it = stream(scn) if remote is None else None
        run = _RunBuffer()
        try:
            while True:
                if remote is None:
                    ended = await asyncio.to_thread(self._advance, gen, it, run)
                else:
                    windows, ended = await remote.advance()
                    for window in windows:
                        run.add(*window)
                if gen != self.generation:  # superseded by a newer request: drop it
                    (it if remote is None else remote).close()
                    return
                if ended:
                    break
                async with self._publishing():
                    self.chunk = (gen, run.take(), run.progress)
                    self.progress = run.progress
                await asyncio.sleep(0)  # let the loop flush this window to the browser
            async with self._publishing():
                self._finish(gen, scn, run)
        except Exception as exc:  # noqa: BLE001 - reported in the banner, session keeps working
            async with self._publishing():
                self._fail(gen, exc)
            return
        await self.update_beam()  # after the chain's numbers are out: the overlay never delays them

    def _advance(self, gen, it, run) -> bool:
        """In a worker thread: the solver's windows into ``run`` until a push to the views is due or
        a newer request supersedes the run; True once the run has ended. One hop to the event loop
        per push, not per window: with 20 sessions asking at once, each window waited its turn on
        the loop behind the others (benchmarks/load_test.py)."""
        for item in it:
            run.add(*item)
            if gen != self.generation or (run.due() and run.progress < 1.0):
                return False
        return True

    def _begin(self):
        requested = getattr(self, "_requested_at", None) or time.perf_counter()
        try:
            scn = self.current_scenario()
        except ScenarioError as exc:
            self._set_errors(exc)
            return None
        self.generation += 1
        gen = self.generation
        self._run_requested_at = requested
        self.errors = {}
        if self.message_kind == "danger":
            self.message = ""
        self.param.update(running=True, progress=0.0, nonlinear_result=None, nonlinear_message="")
        self.started = (gen, scn)
        return gen, scn

    def _finish(self, gen, scn, run):
        if gen != self.generation:
            return
        result = concat_results(run.parts)
        if run.pending:
            self.chunk = (gen, run.take(), 1.0)
        self.last_latency_s = time.perf_counter() - self._run_requested_at
        at_peak = int(np.argmin(np.abs(result.t - result.summary["peak_tip_deflection_time_s"])))
        self.param.update(scenario=scn, result=result, running=False, progress=1.0, cursor=at_peak)

    def _fail(self, gen, exc):
        if gen != self.generation:
            return
        if isinstance(exc, (wispsim.SimulationError, ScenarioError, FloatingPointError)):
            text = f"The run failed: {exc}. The previous result is still shown."
        else:
            log.error("run failed", exc_info=exc)
            text = f"Internal error in the run: {exc!r}. The previous result is still shown."
        self.param.update(running=False, progress=0.0, message=text, message_kind="danger")
        self.param.trigger("result")  # views redraw the previous good result

    # ---- the continuous beam overlay -----------------------------------------------------------
    def _beam_wanted(self, scn) -> bool:
        return self.overlay_beam and scn is not None and scn.data["model"] == "linear"

    def _beam_run(self, scn):
        """The continuous beam on ``scn`` (a few ms), or an error text."""
        try:
            return wispsim.simulate(scn.with_overrides({"model": "continuum"}))
        except (wispsim.SimulationError, ScenarioError, ValueError, FloatingPointError) as exc:
            return f"The continuous beam did not run on this scenario: {exc}"

    def _publish_beam(self, gen, res):
        if gen != self.generation:
            return
        if isinstance(res, str):
            self.param.update(beam_result=None, message=res, message_kind="warning")
        else:
            self.beam_result = res

    async def update_beam(self):
        """Run the continuous beam for the overlay on the shown chain run (or clear the overlay).
        The previous beam curves stay drawn until the new ones replace them."""
        scn, gen = self.scenario, self.generation
        if not self._beam_wanted(scn):
            async with self._publishing():
                self.beam_result = None
            return
        res = await asyncio.to_thread(self._beam_run, scn)
        async with self._publishing():
            self._publish_beam(gen, res)

    async def check_nonlinear(self):
        """Run the current scenario with the nonlinear model and publish it for overlay."""
        if self.scenario is None:
            return
        gen = self.generation
        try:
            scn = self.scenario.with_overrides({"model": "nonlinear"})
        except ScenarioError as exc:
            async with self._publishing():
                self.nonlinear_message = describe_error(exc)
            return
        async with self._publishing():
            self.param.update(nonlinear_running=True, nonlinear_message="running the nonlinear model…")
        try:
            res = await asyncio.get_running_loop().run_in_executor(nonlinear_pool(), wispsim.simulate, scn)
        except BrokenProcessPool:
            discard_nonlinear_pool()
            msg, res = "The nonlinear worker process stopped (out of memory?); press the button to try again.", None
        except (wispsim.SimulationError, ScenarioError, ValueError) as exc:
            msg = f"The nonlinear run failed: {exc}"
            res = None
        except Exception as exc:  # noqa: BLE001
            log.exception("nonlinear run failed")
            msg, res = f"The nonlinear run failed: {exc!r}", None
        else:
            s, lin = res.summary, self.result.summary if self.result is not None else None
            msg = f"nonlinear: peak M {s['peak_root_moment_Nm']:.4g} N·m, peak tip {s['peak_tip_deflection_m']:.4g} m"
            if lin:
                msg += (f" (linear: {lin['peak_root_moment_Nm']:.4g} N·m, "
                        f"{lin['peak_tip_deflection_m']:.4g} m)")
        async with self._publishing():
            if gen != self.generation:
                self.nonlinear_running = False
            else:
                self.param.update(nonlinear_result=res, nonlinear_message=msg, nonlinear_running=False)

    # ---- compare -----------------------------------------------------------------------------
    def pin(self):
        r = self.result
        if r is None:
            return
        label = (f"pin {len(self.pinned) + 1}: {r.scenario.data['name']} "
                 f"(peak M {r.summary['peak_root_moment_Nm']:.3g} N·m)")
        entry = {"label": label, "t": r.t, "M": r.root_moment, "tip_x": r.tip_x, "tip_y": r.tip_y,
                 "length": r.length}
        self.pinned = (self.pinned + [entry])[-MAX_PINS:]

    def clear_pins(self):
        self.pinned = []

    # ---- share: URL, files -------------------------------------------------------------------
    def url_query(self) -> dict:
        """Short URL state: the preset plus only the fields that differ from it (compact JSON)."""
        scn = self.scenario
        if scn is None:
            return {}
        base = (Scenario.from_dict(wispsim.PRESETS[self.preset]).to_dict() if self.preset in wispsim.PRESETS
                else Scenario.defaults())
        diff = _diff(base, scn.to_dict())
        if self.preset in wispsim.PRESETS and diff.get("description") == _edit_note(self.preset, base, scn.to_dict()):
            del diff["description"]  # made again from the fields when the link is opened
        q = {"preset": self.preset}
        if diff:
            q["s"] = json.dumps(diff, separators=(",", ":"), allow_nan=False)
        return q

    def scenario_from_query(self, query: dict) -> tuple[Scenario, str]:
        """Validate URL parameters (``preset``, ``s``) with the core's validator. Raises ScenarioError."""
        preset = query.get("preset") or "fig1"
        if preset != "custom" and preset not in wispsim.PRESETS:
            raise ScenarioError([("preset", f"unknown preset {preset!r} (known: {', '.join(PRESET_NAMES)}, custom)")])
        base = Scenario.defaults() if preset == "custom" else Scenario.from_dict(wispsim.PRESETS[preset]).to_dict()
        text = query.get("s")
        if not text:
            return Scenario.from_dict(base), preset
        if len(text) > MAX_URL_CHARS:
            raise ScenarioError([("s", f"{len(text)} characters is over the {MAX_URL_CHARS}-character limit")])
        try:
            over = json.loads(text, parse_constant=_reject_constant)
        except (ValueError, RecursionError) as exc:
            raise ScenarioError([("s", f"not valid JSON: {exc}")]) from None
        if not isinstance(over, dict):
            raise ScenarioError([("s", f"expected a JSON object, got {type(over).__name__}")])
        return Scenario.from_dict(_merge(base, over)), preset

    def load_query(self, query: dict, run: bool = True) -> bool:
        """Load the scenario in the URL; a bad URL gives a message and Fig. 1. Returns success."""
        try:
            scn, preset = self.scenario_from_query(query)
        except ScenarioError as exc:
            self.load_preset("fig1", run=run)
            self.message = f"The scenario in the link was not loaded ({describe_error(exc)}); showing Fig. 1."
            self.message_kind = "warning"
            return False
        self.load_scenario(scn, preset=preset, run=run)
        return True

    def load_upload(self, data, filename: str = "upload") -> bool:
        """Load an uploaded scenario JSON (parsed only as data by Scenario.from_json). Returns success."""
        if data is None:
            return False
        if isinstance(data, str):
            data = data.encode("utf-8", "surrogatepass")
        if not isinstance(data, (bytes, bytearray)):
            self.message, self.message_kind = f"{filename}: not a file", "danger"
            return False
        if len(data) > MAX_UPLOAD_BYTES:
            self.message = (f"{filename}: {len(data)} bytes is over the {MAX_UPLOAD_BYTES // 1000} kB upload "
                            "limit; nothing was loaded")
            self.message_kind = "danger"
            return False
        try:
            scn = Scenario.from_json(bytes(data))
        except ScenarioError as exc:
            self.message = f"{filename} was not loaded: {describe_error(exc)}"
            self.message_kind = "danger"
            return False
        self.load_scenario(scn, preset="custom", run=True,
                           message=f"Loaded {filename}: {scn.data['name']}")
        self.message_kind = "success"
        return True

    def csv_text(self) -> str:
        return self.result.to_csv() if self.result is not None else ""

    def scenario_json(self) -> str:
        return self.scenario.to_json() if self.scenario is not None else ""

    def file_stem(self) -> str:
        name = self.scenario.data["name"] if self.scenario is not None else "scenario"
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:60]
        return f"wispsim-{safe or 'scenario'}"
