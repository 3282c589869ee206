"""Where the dashboard's sweeps run: the Dask scheduler named by WISPSIM_DASK_SCHEDULER, or in-process.

One ``distributed.Client`` per scheduler address is shared by every session of the server process
(connecting costs a round trip and a loop thread; sessions only submit through it). A client whose
scheduler went away is closed and replaced on the next use. Everything here blocks: call it from a
worker thread, never from the server's event loop.
"""

from __future__ import annotations

import os
import threading

SCHEDULER_ENV = "WISPSIM_DASK_SCHEDULER"
CONNECT_TIMEOUT_S = 5.0

_lock = threading.Lock()
_clients: dict = {}


def scheduler_address() -> str:
    """The configured scheduler address ("" when sweeps run in-process)."""
    return os.environ.get(SCHEDULER_ENV, "").strip()


class DaskUnavailable(RuntimeError):
    """The scheduler did not answer, or has no workers (the message says which, with the address)."""


def client(address: str):
    """A connected client for ``address`` with at least one worker (raises DaskUnavailable)."""
    from distributed import Client

    with _lock:
        c = _clients.get(address)
        if c is not None and c.status != "running":
            _clients.pop(address)
            try:
                c.close(timeout=1)
            except Exception:  # noqa: BLE001 - the scheduler is gone: nothing left to close cleanly
                pass
            c = None
        if c is None:
            try:
                c = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
            except Exception as exc:  # OSError / TimeoutError from the connection, ValueError from a bad address
                raise DaskUnavailable(f"the Dask scheduler at {address} did not answer within "
                                      f"{CONNECT_TIMEOUT_S:.0f} s ({type(exc).__name__}: {exc})") from None
            _clients[address] = c
    try:
        n = len(c.nthreads())
    except Exception as exc:  # noqa: BLE001 - lost between the check and the call
        raise DaskUnavailable(f"the Dask scheduler at {address} stopped answering ({type(exc).__name__})") from None
    if n == 0:
        raise DaskUnavailable(f"the Dask scheduler at {address} has no workers")
    return c


def workers(c) -> int:
    return len(c.nthreads())


def threads(c) -> int:
    return max(1, sum(c.nthreads().values()))


def is_connected(c) -> bool:
    return c is not None and c.status == "running"
