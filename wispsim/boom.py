"""Boom properties: WISP tube geometry to bending stiffness (paper Sec. III)."""

import math


def tube_second_moment(outer_diameter: float, wall: float) -> float:
    """Second moment of area of a thin-walled tube, I = pi/64 (D^4 - (D - 2t)^4), in m^4."""
    inner = outer_diameter - 2.0 * wall
    return math.pi / 64.0 * (outer_diameter**4 - inner**4)
