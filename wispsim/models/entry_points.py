"""The entry points of the two linear models (the chain and the beam): one fast path computed in
windows of outputs, for one run or for runs that differ only in the spin, and one reference path."""

from __future__ import annotations

from ..inputs import ScenarioInputs
from ..result import Result


class WindowedModel:
    """``simulate``, ``simulate_batch`` and ``stream`` of a model given its ``prepare(inputs)`` (its
    time functions and constants), ``fast_windows(preps, chunk_points)`` (yields (progress, a Result
    window per run)) and ``reference(prep)``."""

    def __init__(self, prepare, fast_windows, reference):
        self.prepare, self.fast_windows, self.reference = prepare, fast_windows, reference

    def simulate(self, inputs: ScenarioInputs, method: str = "fast") -> Result:
        """The model on a scenario. ``method``: "fast" (Magnus) or "reference" (DOP853, rtol 1e-10)."""
        if method == "fast":
            (_, (result,)), = self.fast_windows([self.prepare(inputs)], None)
            return result
        if method == "reference":
            return self.reference(self.prepare(inputs))
        raise ValueError(f"method must be 'fast' or 'reference', not {method!r}")

    def simulate_batch(self, preps: list) -> list[Result]:
        """The fast path of runs with one ``batch_key`` of their prepared inputs (that differ only in
        the spin), computed together: each result is its own ``simulate``'s to round-off."""
        (_, results), = self.fast_windows(preps, None)
        return results

    def stream(self, inputs: ScenarioInputs, chunk_points: int):
        """Fast path in windows of ``chunk_points`` outputs: yields (progress 0..1, Result window)."""
        for progress, (result,) in self.fast_windows([self.prepare(inputs)], chunk_points):
            yield progress, result
