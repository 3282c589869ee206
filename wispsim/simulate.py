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
    try:
        return _peaks(beam.simulate(ScenarioInputs(_as_beam(scenario))))
    except SimulationError:
        return {}


def _as_beam(scenario: Scenario) -> Scenario:
    raw = scenario.to_dict()
    raw["model"] = "continuum"
    return Scenario.from_dict(raw)


def _peaks(result: Result) -> dict:
    s = result.summary
    return {"beam_peak_tip_deflection_m": s["peak_tip_deflection_m"], "beam_peak_root_moment_Nm": s["peak_root_moment_Nm"]}


def simulate_stream(scenario: Scenario | dict, chunk_points: int = 300):
    """Progressive simulation: yields (progress 0..1, Result for the next window of output times).

    Windows do not overlap; ``concat_results`` of all parts equals ``simulate(scenario)`` to
    round-off (1e-12 relative: each window's propagators are one product, which BLAS rounds with
    its size). A model that cannot stream (the nonlinear chain) yields one window.
    """
    scenario = _validated(scenario)
    start = time.perf_counter()
    extra = beam_peaks(scenario) if scenario.data["model"] == "linear" else {}
    for progress, part in MODELS[scenario.data["model"]].stream(ScenarioInputs(scenario), chunk_points):
        part.summary_extra.update(extra)
        part.compute_time_s = time.perf_counter() - start
        yield progress, part


# Runs computed together at most: past 8 the CPU per run levels off (benchmarks/bench_sweep.py
# --batches), and a batch holds every run's step propagators at once, steps x n x n floats each (n:
# the state's size), in a few arrays of at most BATCH_FLOATS (32 MB).
BATCH_RUNS = 8
BATCH_FLOATS = 1 << 22


def simulate_batch(scenarios, beam_peaks: bool = True) -> list:
    """Simulate many scenarios (for sweeps and limits): a Result per scenario, or the exception it
    raised, in order.

    Scenarios of the paper's chain or of the continuous beam that differ only in the spin (equal
    ``Prepared.batch_key``: one step grid, the same matrices) are computed together, up to
    BATCH_RUNS at a time: each numpy call of the fast path then works for all of them, which shares
    its fixed cost (docs/sweeps.md, "Throughput"), and each Result is
    its own ``simulate``'s to round-off (tests/test_batch.py). A batch that fails runs again one by
    one, so each scenario gets its own result or exception. ``beam_peaks``: the chain's results
    carry the continuous beam's peaks, as ``simulate``'s do (a sweep's table has no column for
    them)."""
    results: list = [None] * len(scenarios)
    groups: dict = {}
    for i, sc in enumerate(scenarios):
        try:
            sc = _validated(sc)
            model = MODELS[sc.data["model"]]
            if model is nonlinear:
                results[i] = simulate(sc)
                continue
            prep = model.Prepared(ScenarioInputs(sc))
            groups.setdefault((sc.data["model"], prep.batch_key()), []).append((i, prep))
        except Exception as exc:  # recorded per scenario: a sweep goes on
            results[i] = exc
    for (name, _), members in groups.items():
        prep = members[0][1]
        most = max(1, min(BATCH_RUNS, BATCH_FLOATS // (len(prep.steps().nodes) * prep.state_size**2)))
        count = -(-len(members) // most)  # batches of even sizes: 10 runs as 5 + 5, not 8 + 2
        bounds = [len(members) * k // count for k in range(count + 1)]
        for a, b in zip(bounds[:-1], bounds[1:]):
            _run_batch(MODELS[name], members[a:b], results)
    if beam_peaks:
        chains = [i for i, r in enumerate(results) if isinstance(r, Result) and r.model == "linear"]
        beams = simulate_batch([_as_beam(results[i].scenario) for i in chains], beam_peaks=False)
        for i, b in zip(chains, beams):
            if isinstance(b, Result):
                results[i].summary_extra.update(_peaks(b))
    return results


def _run_batch(model, members, results) -> None:
    start = time.perf_counter()
    try:
        batch = model.simulate_batch([prep for _, prep in members])
    except Exception as exc:  # one of them failed: each on its own, for its own result or exception
        if len(members) == 1:
            results[members[0][0]] = exc
        else:
            for member in members:
                _run_batch(model, [member], results)
        return
    elapsed = (time.perf_counter() - start) / len(members)
    for (i, _), result in zip(members, batch):
        result.compute_time_s = elapsed
        results[i] = result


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
