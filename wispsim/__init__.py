"""wispsim: extrusion / retraction of a flexible boom from a rotating base (Banerjee & Kane 1989)."""

from .allocator import reuse_freed_memory

reuse_freed_memory()

from .presets import PRESETS, preset
from .result import Result
from .scenario import Scenario, ScenarioError
from .simulate import SimulationError, concat_results, simulate, simulate_batch, simulate_stream, spinning_frequencies
from .sweep import sweep
from .limit import limit

__all__ = ["simulate", "preset", "PRESETS", "Scenario", "ScenarioError", "SimulationError", "Result",
           "simulate_stream", "simulate_batch", "concat_results", "spinning_frequencies", "sweep", "limit"]
__version__ = "0.1.0"
