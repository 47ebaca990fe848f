"""A real Dask cluster for the tests: a `dask scheduler` and `dask worker` processes on the
loopback, each in a process group of its own (a nanny and its worker die together)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port nothing listens on now (127.0.0.1)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_dask(*args: str) -> subprocess.Popen:
    """``python -m dask ARGS`` with this checkout's needlebot on its path."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "dask", *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own process group: the nanny and its worker die together
    )


def kill_dask(proc: subprocess.Popen) -> None:
    """SIGKILL the process group of ``proc`` (if still running) and reap it."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)


@contextmanager
def dask_processes(names: tuple[str, ...] = ("w1", "w2")) -> Iterator[tuple[str, dict]]:
    """(scheduler address, {worker name: process}): a scheduler and one single-threaded worker
    per name, all killed on exit."""
    from distributed import Client

    address = f"tcp://127.0.0.1:{free_port()}"
    port = address.rsplit(":", 1)[1]
    procs = [start_dask("scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard")]
    workers = {}
    try:
        for name in names:
            workers[name] = start_dask(
                "worker", address, "--name", name, "--nthreads", "1", "--no-dashboard",
                "--host", "127.0.0.1", "--death-timeout", "60",
            )  # fmt: skip
        with Client(address, timeout=60) as client:
            client.wait_for_workers(len(names), timeout=120)
        yield address, workers
    finally:
        for proc in [*workers.values(), *procs]:
            kill_dask(proc)
