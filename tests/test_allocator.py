"""Importing wispsim keeps freed memory for reuse (wispsim.allocator): a run's large temporaries
are not faulted in afresh each time. Checked by the minor page faults of repeated runs of 0.5 MB temporaries,
in a fresh interpreter with and without wispsim imported."""

import os
import platform
import subprocess
import sys

import pytest

PROBE = """
import resource, sys
import numpy as np
if sys.argv[1] == "wispsim":
    import wispsim
def run():  # like a solver run: several 0.5 MB temporaries alive at once, then freed
    work = [np.ones(1 << 16) for _ in range(8)]
for _ in range(3):
    run()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(50):
    run()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def faults(mode: str, env: dict | None = None) -> int:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True,
                         env={**os.environ, **(env or {})})
    return int(out.stdout.strip())


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's mallopt only")
@pytest.mark.parametrize("env", [{}, {"MALLOC_TRIM_THRESHOLD_": "65536"}], ids=["default", "dask-nanny"])
def test_freed_temporaries_are_reused_not_faulted_in_again(env):
    """Also in the environment Dask's nanny gives its workers (a 64 KiB trim threshold)."""
    plain, with_wispsim = faults("plain", env), faults("wispsim", env)
    assert plain > 50 * 500  # each run faults in most of its 8 x 128 pages afresh
    assert with_wispsim < plain / 50
