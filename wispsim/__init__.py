"""wispsim: extrusion / retraction of a flexible boom from a rotating base (Banerjee & Kane 1989)."""

from .presets import PRESETS, preset
from .result import Result
from .scenario import Scenario, ScenarioError
from .simulate import SimulationError, simulate

__all__ = ["simulate", "preset", "PRESETS", "Scenario", "ScenarioError", "SimulationError", "Result"]
__version__ = "0.1.0"
