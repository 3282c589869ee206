"""The "Limits" card: for the scenario on screen, the shortest deployment duration and the highest
spin rate that keep the peak root moment M <= allowable x margin and the linear model valid.

Each answer is ``wispsim.limit`` (a scan of the range, then bisection to 0.5 % of it; docs/sweeps.md,
"Limits") over ``deployment.duration_s`` or the sweep pseudo-field ``spin.rate_deg_s``. They run on
demand, in a worker thread, in-process: about 26 Fig. 1-size runs each (~1-3 s). A lost Dask task
would read as an unsafe value and move the limit, so they do not go to a cluster. The progress
and the answers are pushed from the event loop (polling). A click on an answer loads its limiting
scenario through ``on_load(scenario)``. No physics here.
"""

from __future__ import annotations

import asyncio
import html
import threading

import panel as pn

import wispsim
from wispsim import Scenario, ScenarioError
from wispsim.sweep import build_scenario

from sweep_view import renamed

POLL_S = 0.25
DURATION_MIN_S = 10.0  # the short end of the duration search (the long end: the scenario's own limit)
SMOOTH_DURATION_MAX_S = 5000.0  # a smooth profile's long end (a paper profile stops at its t_max_s)
RATE_MAX_DEG_S = 20.0  # the fast end of the spin-rate search (the validator allows up to ~29 deg/s)
EXPECTED_RUNS = 26  # a search's runs with limit()'s defaults: a 21-point scan, then ~5 bisections


def requirements(margin: float) -> list[str]:
    return [f"root_moment_ratio<={margin:.6g}", "linear_valid"]


def questions(scenario: Scenario) -> list[dict]:
    """The searches for this scenario: {"key", "field", "between", "what"}; a search that does not
    apply (no deployment, a tabulated spin) has "skip" with the reason instead."""
    dep = scenario.deployment
    out = []
    if dep.get("operation") == "fixed":
        out.append({"key": "duration", "skip": "no deployment (fixed length): no duration to shorten"})
    else:
        hi = float(dep["t_max_s"]) if dep.get("profile") == "paper" else SMOOTH_DURATION_MAX_S
        out.append({"key": "duration", "field": "deployment.duration_s", "between": (DURATION_MIN_S, hi),
                    "what": "Shortest deployment", "unit": "s"})
    if scenario.spin.get("kind") == "table":
        out.append({"key": "rate", "skip": "a tabulated spin history is not rescaled: no single spin rate"})
    else:
        out.append({"key": "rate", "field": "spin.rate_deg_s", "between": (0.0, RATE_MAX_DEG_S),
                    "what": "Highest spin rate", "unit": "deg/s"})
    return out


def limiting_value(res) -> float | None:
    """The value to load: the limit, or for a range that is safe throughout, its unsafe-side end."""
    if res.status == "limit":
        return res.limit
    if res.status == "all_safe":
        return res.between[0] if res.safe_end == "high" else res.between[1]
    return None


def answer_text(q: dict, res, margin: float) -> str:
    """One line of the card (HTML-escaped where it quotes the model)."""
    if "skip" in q:
        return html.escape(q["skip"])
    what, unit = q["what"], q["unit"]
    lo, hi = res.between
    bound = "the allowable" if margin == 1.0 else f"allowable × {margin:g}"
    if res.status == "limit":
        s = res.summary or {}
        ratio = s.get("root_moment_ratio")
        bits = [f"M / allowable {ratio:.3g}" if ratio is not None else "",
                "linear valid" if s.get("linear_valid") else ""]
        why = html.escape("; ".join(res.failed))
        return (f"{what}: <b>{res.limit:.4g} {unit}</b> ({', '.join(b for b in bits if b)}); "
                f"{res.first_unsafe:.4g} {unit} fails: {why}. {res.runs} runs, scan {res.scan['spacing']:.3g} {unit}.")
    if res.status == "all_safe":
        end = lo if res.safe_end == "high" else hi
        return (f"{what}: the whole range {lo:g}..{hi:g} {unit} keeps M within {bound} and the model valid "
                f"(at {end:g} {unit} too). {res.runs} runs.")
    return (f"{what}: no value in {lo:g}..{hi:g} {unit} keeps M within {bound} with the model valid "
            f"({html.escape('; '.join(res.failed))}). {res.runs} runs.")


class LimitsView(pn.viewable.Viewer):
    """The card and its logic; ``compute()`` and ``load()`` work without a server (tests)."""

    def __init__(self, get_scenario, on_load, **params):
        super().__init__(**params)
        self.get_scenario = get_scenario
        self.on_load = on_load
        self.margin = pn.widgets.FloatSlider(label="Margin: M ≤ allowable ×", start=0.1, end=2.0, step=0.05, value=1.0,
                                             sizing_mode="stretch_width")
        self.button = pn.widgets.Button(label="Find the limits", color="primary", width=150,
                                        css_classes=["ws-limits-run"])
        self.progress = pn.indicators.Progress(value=0, max=100, sizing_mode="stretch_width", bar_color="info",
                                               height=8, margin=(12, 10))
        self.status = pn.pane.HTML("Press <b>Find the limits</b> for the scenario on screen.",
                                   sizing_mode="stretch_width", css_classes=["ws-limits-status"])
        self.lines = {k: pn.pane.HTML("", sizing_mode="stretch_width", css_classes=[f"ws-limits-{k}"])
                      for k in ("duration", "rate")}
        self.loads = {k: pn.widgets.Button(label="Load it", width=90, disabled=True, css_classes=[f"ws-limits-load-{k}"])
                      for k in ("duration", "rate")}
        for k, b in self.loads.items():
            b.on_click(lambda e, k=k: self.load(k))
        self.button.on_click(self._on_click)
        self.results: dict = {}
        self.base: Scenario | None = None
        self.margin_used = 1.0
        self.error = ""
        self.running = False
        self.done = self.planned = 0
        self._lock = threading.Lock()
        self._layout = None

    # ---- logic ---------------------------------------------------------------------------------
    def compute(self):
        """Both searches for the scenario on screen (blocking; the app calls it in a worker thread)."""
        self.running, self.error, self.results = True, "", {}
        try:
            base = self.get_scenario()
            if base is None:
                raise ScenarioError([("scenario", "the scenario on screen is not valid: fix the marked fields")])
            base = base if isinstance(base, Scenario) else Scenario.from_dict(base)
            self.base, self.margin_used = base, float(self.margin.value)
            qs = questions(base)
            plans = {q["key"]: EXPECTED_RUNS for q in qs if "skip" not in q}  # until each search says
            self.done, self.planned = 0, sum(plans.values())
            for q in qs:
                if "skip" in q:
                    self.results[q["key"]] = (q, None)
                    continue
                before = self.done

                def progress(runs, planned, key=q["key"], before=before):
                    plans[key] = planned
                    self.done, self.planned = before + runs, sum(plans.values())

                res = wispsim.limit(base, q["field"], between=q["between"],
                                    require=requirements(self.margin_used), progress=progress)
                self.done = before + res.runs
                with self._lock:
                    self.results[q["key"]] = (q, res)
        except ScenarioError as exc:
            self.error = "; ".join(f"{f}: {m}" for f, m in exc.errors)
        except Exception as exc:  # noqa: BLE001 - shown on the card; the app keeps running
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            self.running = False

    def limiting_scenario(self, key: str) -> Scenario | None:
        q, res = self.results.get(key, (None, None))
        value = None if res is None else limiting_value(res)
        if value is None or self.base is None:
            return None
        name = f"{self.base.data.get('name', 'scenario')} · {q['what'].lower()} {value:.4g} {q['unit']}"
        if self.margin_used != 1.0:
            name += f" (M ≤ allowable × {self.margin_used:g})"
        return renamed(build_scenario(self.base.to_dict(), {q["field"]: value}), name)

    def load(self, key: str):
        scn = self.limiting_scenario(key)
        if scn is not None:
            self.on_load(scn)

    def refresh(self):
        self.progress.value = int(round(100 * min(self.done, self.planned) / max(self.planned, 1)))
        if self.running:
            self.status.object = f"searching… {self.done} runs"
        elif self.error:
            self.status.object = f"⚠ {html.escape(self.error)}"
        elif self.base is not None:
            self.progress.value = 100
            self.status.object = (f"For <b>{html.escape(str(self.base.data.get('name', '')))}</b>, with M ≤ allowable × "
                                  f"{self.margin_used:g} and the linear model valid:")
        with self._lock:
            results = dict(self.results)
        for k, line in self.lines.items():
            q, res = results.get(k, (None, None))
            line.object = "" if q is None else answer_text(q, res, self.margin_used)
            self.loads[k].disabled = self.running or self.limiting_scenario(k) is None

    # ---- server --------------------------------------------------------------------------------
    async def _on_click(self, event=None):
        if self.running:
            return
        doc = pn.state.curdoc
        push = ((lambda: doc.add_next_tick_callback(self.refresh))
                if doc is not None and doc.session_context is not None else self.refresh)
        self.button.disabled = True
        self.running, self.done = True, 0
        push()
        try:
            task = asyncio.ensure_future(asyncio.to_thread(self.compute))
            while not task.done():
                await asyncio.wait({task}, timeout=POLL_S)
                push()
            await task
        finally:
            self.running = False
            self.button.disabled = False
            push()

    def __panel__(self):
        if self._layout is None:
            rows = [pn.Row(self.lines[k], self.loads[k], sizing_mode="stretch_width") for k in ("duration", "rate")]
            self._layout = pn.Card(
                pn.pane.HTML("The shortest deployment and the fastest spin that keep the peak root moment within "
                             "the allowable × a margin and the linear model valid (wispsim.limit).",
                             sizing_mode="stretch_width"),
                self.margin, pn.Row(self.button, self.progress, sizing_mode="stretch_width"), self.status, *rows,
                title="Limits", sizing_mode="stretch_width", css_classes=["ws-limits"])
        return self._layout


def limits_panel(get_scenario, on_load):
    """The Limits card. get_scenario(): the scenario on screen (None if invalid). on_load(scenario):
    load a limiting scenario into the dashboard."""
    return LimitsView(get_scenario, on_load)
