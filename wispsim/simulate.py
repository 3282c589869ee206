"""``simulate(scenario) -> Result``: picks the model named by ``scenario.model`` and times it."""

from __future__ import annotations

import time

import numpy as np

from .inputs import ScenarioInputs
from .integrate import SimulationError
from .models import beam, chain, nonlinear
from .result import Result
from .scenario import Scenario

MODELS = {"linear": chain, "nonlinear": nonlinear, "continuum": beam}

__all__ = ["simulate", "simulate_stream", "simulate_batch", "concat_results", "spinning_frequencies",
           "SimulationError", "MODELS"]


def _validated(scenario) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else Scenario.from_dict(scenario)


def simulate(scenario: Scenario | dict, method: str = "fast") -> Result:
    """Simulate a scenario with its model. ``method`` (chain models): "fast" (default) or "reference"."""
    scenario = _validated(scenario)
    start = time.perf_counter()
    result = MODELS[scenario.data["model"]].simulate(ScenarioInputs(scenario), method)
    if scenario.data["model"] == "linear":
        result.summary_extra.update(beam_peaks(scenario))
    result.compute_time_s = time.perf_counter() - start
    return result


def beam_peaks(scenario: Scenario) -> dict:
    """The continuous beam's peaks on a chain's scenario: the summary then shows the chain's
    discretization error (chain / beam - 1, docs/model.md, "The continuous beam")."""
    raw = scenario.to_dict()
    raw["model"] = "continuum"
    try:
        s = beam.simulate(ScenarioInputs(Scenario.from_dict(raw))).summary
    except SimulationError:
        return {}
    return {"beam_peak_tip_deflection_m": s["peak_tip_deflection_m"], "beam_peak_root_moment_Nm": s["peak_root_moment_Nm"]}


def simulate_stream(scenario: Scenario | dict, chunk_points: int = 300):
    """Progressive simulation: yields (progress 0..1, Result for the next window of output times).

    Windows do not overlap; ``concat_results`` of all parts equals ``simulate(scenario)`` to
    round-off (1e-12 relative: the blocked propagation groups its products from each window's
    start). A model that cannot stream (the nonlinear chain) yields one window.
    """
    scenario = _validated(scenario)
    start = time.perf_counter()
    extra = beam_peaks(scenario) if scenario.data["model"] == "linear" else {}
    for progress, part in MODELS[scenario.data["model"]].stream(ScenarioInputs(scenario), chunk_points):
        part.summary_extra.update(extra)
        part.compute_time_s = time.perf_counter() - start
        yield progress, part


def simulate_batch(scenarios) -> list:
    """Simulate many scenarios (for sweeps): a Result per scenario, or the exception it raised.

    Each run is already batched over its time steps (all step exponentials in one vectorised call);
    stacking several runs into one batch was measured slower (memory-bound), so runs go one by one
    and a failure is recorded in place while the others go on.
    """
    results: list = []
    for sc in scenarios:
        try:
            results.append(simulate(sc))
        except Exception as exc:  # recorded per scenario: a sweep goes on
            results.append(exc)
    return results


def concat_results(parts: list[Result]) -> Result:
    """Join consecutive windows from ``simulate_stream`` into one Result."""
    first = parts[0]
    if len(parts) == 1:
        return first
    joined = {name: np.concatenate([getattr(p, name) for p in parts]) for name in
              ("t", "length", "n_links", "d", "tip_x", "tip_y", "root_moment_1", "root_moment_2", "q", "qdot",
               "x_particles", "y_particles", "omega")}
    for name in ("sample_spacing", "slope"):  # the continuous beam's
        if getattr(first, name) is not None:
            joined[name] = np.concatenate([getattr(p, name) for p in parts])
    return Result(scenario=first.scenario, switch_times=first.switch_times, deployment_duration=first.deployment_duration,
                  link_length=first.link_length, exit_offset=first.exit_offset, model=first.model,
                  method=first.method, compute_time_s=parts[-1].compute_time_s, notes=list(first.notes),
                  summary_extra=dict(first.summary_extra), **joined)


def spinning_frequencies(scenario: Scenario, length: float) -> dict:
    """Natural frequencies at outside length ``length`` under the spin at t = 0, from the scenario's
    model (the nonlinear chain linearised about the straight boom is the linear chain)."""
    return MODELS[scenario.data["model"]].spinning_frequencies(scenario, length)
