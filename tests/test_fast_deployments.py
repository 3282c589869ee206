"""The fast paths on fast deployments, against their reference paths (DOP853, rtol 1e-10): the
question the product answers is how fast one may deploy, so the fast path's 1e-4 bar must hold
there too, not only on the paper's cases. The step follows the length timescale l / |l_dot|
(``integrate.length_limited``)."""

import numpy as np
import pytest

import wispsim

DEG = np.pi / 180


def _fast(model: str, operation: str):
    short, long_ = 15.0, 60.0
    lengths = (short, long_) if operation == "extrude" else (long_, short)
    return wispsim.Scenario.from_dict({
        "model": model, "spin": {"kind": "constant", "omega_rad_s": [DEG, 0.0, 0.0]},
        "deployment": {"operation": operation, "initial_length_m": lengths[0], "final_length_m": lengths[1],
                       "profile": "smooth", "duration_s": 300.0, "hold_s": 10.0}})


@pytest.mark.parametrize("model", ["linear", "continuum"])
@pytest.mark.parametrize("operation", ["extrude", "retract"])
def test_a_fast_deployment_is_within_the_fast_paths_bar(model, operation):
    sc = _fast(model, operation)
    fast, ref = wispsim.simulate(sc), wispsim.simulate(sc, method="reference")
    tip = np.abs(ref.tip_y).max()
    # measured: chain 2.0e-5 / 4.1e-5 in M (extrusion / retraction), beam 4.7e-5 / 6.2e-5; tips below
    # 5e-6 (1 s steps: 1.5-2e-4 in M)
    assert np.abs(fast.tip_y - ref.tip_y).max() < 2e-5 * tip
    assert np.abs(fast.root_moment - ref.root_moment).max() < 1e-4 * np.abs(ref.root_moment).max()
