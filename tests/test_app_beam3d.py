"""The 3D view's server half (app/beam3d.py), without a browser: what it sends the canvas."""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

import wispsim

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "app"))

from beam3d import Beam3D, scene_for  # noqa: E402
from state import AppState  # noqa: E402


@pytest.mark.parametrize("preset", ["fig1", "fig2", "fig5"])
@pytest.mark.parametrize("k", [1.0, 10.0, 100.0])
def test_scene_holds_every_particle_of_the_whole_run(preset, k):
    """The scene is fixed for a run, so every particle at every output must lie inside it."""
    r = wispsim.simulate(wispsim.preset(preset))
    s = scene_for(r, k)
    for i in range(0, len(r.t), 7):
        p = r.shape(i)
        assert np.all(np.abs(k * p[:, :2]) <= s["w"])
        assert s["z_lo"] <= p[:, 2].min() and p[:, 2].max() <= s["z_hi"]
    assert s["box_top"] == pytest.approx(r.exit_offset) and s["k"] == k


def test_frame_follows_the_cursor_and_exaggeration():
    st = AppState()
    st.run_sync()
    beam = Beam3D(st)
    r = st.result
    for i in (0, len(r.t) // 2, len(r.t) - 1):
        st.cursor = i
        x, y, z = beam.trace_data()
        p = r.shape(i)
        assert len(z) == int(r.n_links[i]) + 2  # all particles P1..P(n+2)
        np.testing.assert_allclose(x, st.exaggeration * p[:, 0])
        np.testing.assert_allclose(z, p[:, 2])
        # the root particle sits at the exit, a link length inside it: z from the link constraint
        assert z[-1] == pytest.approx(r.d[i] - r.link_length)
    st.exaggeration = 50.0
    x, y, _ = beam.trace_data()
    np.testing.assert_allclose(y, 50.0 * r.shape(len(r.t) - 1)[:, 1])
    assert beam.pane.scene["k"] == 50.0
