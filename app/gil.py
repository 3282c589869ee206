"""The interpreter's thread switch interval in the server process.

The event loop's thread gives up the GIL at every socket operation and waits to take it back; while
a run's solver steps in a worker thread (state.py), each wait lasted up to the switch interval,
5 ms by default, several times per message sent. At 1 ms the load test's update latency was lower
in each of two paired runs (benchmarks/load_test.py, 20 sessions: p95 2.6 s against 4.6 s, 3.5 s
against 3.6 s, on a machine at load average 5-7).
"""

import sys

sys.setswitchinterval(0.001)
