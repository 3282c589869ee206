"""Parameter sweeps: grids or random samples of scenarios, run in-process or on Dask.

``sweep(spec)`` returns a pandas DataFrame with one row per scenario. A scenario that is rejected
or whose simulation raises is a row with ``status == "error"`` and the error text, and the sweep
goes on. Results can be written incrementally (``out=``: ``.csv`` appended and fsynced per chunk,
or ``.parquet`` as a directory of part files written atomically per chunk) and an interrupted
sweep resumed (``resume=True``) from the rows already written: rows are keyed by row index and the
spec hash, and a file written by a different spec is refused. The spec format is in
``docs/sweeps.md``.

- ``spec``: parse and validate a spec, expand it into rows, the pseudo-fields.
- ``run``: the unit of work (``run_chunk``), the in-process and Dask back ends, ``sweep``.
- ``sinks``: CSV and parquet output, and reading them back to resume.
- ``table``: the results DataFrame and 2-axis envelopes.
- ``cli``: ``wispsim sweep``.
"""

from .run import MAX_CHUNK, local_cluster, run_chunk, sweep
from .spec import (MAX_SWEEP_ROWS, PSEUDO_FIELDS, Axis, SweepSpec, build_scenario, known_fields, load_spec,
                   parse_spec)
from .table import envelope_grid

__all__ = ["sweep", "parse_spec", "load_spec", "SweepSpec", "Axis", "build_scenario", "run_chunk",
           "local_cluster", "PSEUDO_FIELDS", "MAX_SWEEP_ROWS", "MAX_CHUNK", "envelope_grid", "known_fields"]
