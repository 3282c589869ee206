"""A real Dask cluster on loopback for tests and benchmarks: `dask scheduler` and `dask worker`
subprocesses (the commands of docker-compose.yml's `sweeps` profile) on free ports, each in its own
process group so that a test can kill the scheduler mid-sweep and the rest is always cleaned up.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from process_group import stop_group

BIN = Path(sys.executable).parent
START_TIMEOUT_S = 60


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LoopbackCluster:
    """``with LoopbackCluster(tmp_dir, n_workers=1) as c: c.address``; ``c.kill_scheduler()``."""

    def __init__(self, workdir: Path, n_workers: int = 1):
        self.workdir = Path(workdir)
        self.n_workers = n_workers
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.procs: list[subprocess.Popen] = []
        self.scheduler: subprocess.Popen | None = None

    def _spawn(self, name: str, args: list[str]) -> subprocess.Popen:
        log = open(self.workdir / f"{name}.log", "w")
        proc = subprocess.Popen([str(BIN / "dask"), *args], stdout=log, stderr=subprocess.STDOUT,
                                cwd=self.workdir, start_new_session=True)
        log.close()
        self.procs.append(proc)
        return proc

    def log(self, name: str) -> str:
        return (self.workdir / f"{name}.log").read_text()

    def start(self) -> "LoopbackCluster":
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.scheduler = self._spawn("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                                   "--dashboard-address", f"127.0.0.1:{free_port()}", "--no-show"])
        for i in range(self.n_workers):
            self._spawn(f"worker{i}", ["worker", self.address, "--host", "127.0.0.1", "--nworkers", "1",
                                       "--nthreads", "1", "--memory-limit", "2GiB", "--no-dashboard",
                                       "--local-directory", str(self.workdir / f"w{i}")])
        self.wait_workers(self.n_workers)
        return self

    def client(self, **kwargs):
        from distributed import Client

        return Client(self.address, timeout=10, set_as_default=False, **kwargs)

    def wait_workers(self, n: int) -> None:
        deadline = time.time() + START_TIMEOUT_S
        while True:
            for p in self.procs:
                if p.poll() is not None:
                    names = ["scheduler"] + [f"worker{i}" for i in range(self.n_workers)]
                    raise RuntimeError("a dask process exited:\n" + "\n".join(self.log(n) for n in names))
            try:
                with self.client() as c:
                    c.wait_for_workers(n, timeout=max(1.0, deadline - time.time()))
                    return
            except (OSError, TimeoutError):
                if time.time() > deadline:
                    raise RuntimeError(f"no {n} dask workers in {START_TIMEOUT_S} s:\n{self.log('scheduler')}")
                time.sleep(0.3)

    def executed(self) -> dict[str, int]:
        """{worker address: tasks executed}, counted by each worker itself."""
        with self.client() as c:
            return c.run(lambda dask_worker: dask_worker.state.executed_count)

    def kill_scheduler(self) -> None:
        """SIGKILL: the scheduler vanishes without telling anyone (a crash, a lost host)."""
        if self.scheduler is not None:
            try:
                os.killpg(self.scheduler.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.scheduler.wait(timeout=10)

    def close(self) -> None:
        for p in reversed(self.procs):
            stop_group(p)

    def __enter__(self):
        try:
            return self.start()
        except BaseException:
            self.close()
            raise

    def __exit__(self, *exc):
        self.close()
