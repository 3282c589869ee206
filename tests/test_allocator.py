"""Importing wispsim keeps freed memory for reuse (wispsim.allocator): a run's large temporaries
are not faulted in afresh each time. Checked by the minor page faults of repeated runs of 0.5 MB temporaries,
in a fresh interpreter with and without wispsim imported."""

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


def faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True)
    return int(out.stdout.strip())


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's mallopt only")
def test_freed_temporaries_are_reused_not_faulted_in_again():
    plain, with_wispsim = faults("plain"), faults("wispsim")
    assert plain > 50 * 500  # each run faults in most of its 8 x 128 pages afresh
    assert with_wispsim < plain / 50
