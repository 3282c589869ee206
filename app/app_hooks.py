"""Bokeh's server hooks for `panel serve app`: what every page needs is made when the server
starts, not while the first page opens.

The first page of a fresh server imported the dashboard's modules (numpy, scipy, pandas, pyarrow,
Bokeh's and Panel's models, wispsim) and solved its preset on the server's event loop: about a
second in which no other request was answered (benchmarks/bench_dashboard.py). The modules are
imported here, the paper presets solved once (state.stream keeps them), the solver's worker
processes started (solver_pool.py; ``WISPSIM_SOLVER_PROCS``, default 2 or the cores if fewer, 0 for
none), and the collector's permanent generation takes what the imports made (heap.py, imported last).
"""

import os
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent


def on_server_loaded(server_context):
    if str(HERE) not in sys.path:  # Bokeh puts it there only while it runs this file
        sys.path.insert(0, str(HERE))
    import wispsim
    import beam3d  # noqa: F401
    import library  # noqa: F401
    import limits_view  # noqa: F401
    import report  # noqa: F401
    import state
    import sweep_view  # noqa: F401
    import views  # noqa: F401

    for name in state.PRESET_NAMES:
        for _ in state.stream(wispsim.preset(name)):
            pass
    state.use_solver_processes(int(os.environ.get("WISPSIM_SOLVER_PROCS", min(2, os.cpu_count() or 1))))
    import heap  # noqa: F401
    import panel_patches  # noqa: F401
    import gil  # noqa: F401


def on_server_unloaded(server_context):
    import state

    state.use_solver_processes(0)
