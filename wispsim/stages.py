"""The chain's stages over a scenario's inputs: n(t), d(t) = r + l - nL and the switch times
(docs/model.md, "Stages"). Shared by the two chain models (linear and nonlinear)."""

from __future__ import annotations

import numpy as np

from .deployment import plan as deployment_plan
from .inputs import ScenarioInputs


class ChainStages:
    """A scenario's inputs seen by a chain of link length L."""

    def __init__(self, inputs: ScenarioInputs):
        self.base = inputs
        self.scenario = inputs.scenario
        self.L = inputs.scenario.chain["link_length_m"]
        self.r = inputs.r
        self.spin = inputs.spin
        self.plan = deployment_plan(inputs.scenario.deployment, self.L)
        self.total = inputs.total
        self.t_out = inputs.t_out
        self.breaks = np.concatenate([self.plan.switch_times, inputs.breakpoints])

    def inputs(self, t, n):
        """omega, omega_dot, d, d_dot, d_ddot at times t in stage(s) n (d = r + l - nL; d_dot = l_dot)."""
        omega, omega_dot = self.spin(t)
        length, l_dot, l_ddot = self.plan.kinematics(t)
        return omega, omega_dot, self.r + length - n * self.L, l_dot, l_ddot
