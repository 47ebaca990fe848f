"""Fixtures of the tuning tests: tiny tuning definitions and a throwaway PostgreSQL server.

``postgres_url`` starts a real PostgreSQL cluster (``initdb``/``pg_ctl`` from Debian's
``postgresql`` package) on 127.0.0.1 and a free port, as a non-root user, with trust
authentication on loopback, and removes it after the session. Without the server binaries the
tests that use it are skipped, except under CI (``CI`` set), where that is a failure.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

#: The system user that owns the throwaway cluster when the tests run as root.
PG_USER = "needlebot-pg"

TINY = """
name = "tiny"
trials = 4
[protocol]
delays_ms = [0, 150]
[protocol.loop]
duration_s = {duration_s}
lead_in_s = 0.0
[controller]
name = "pid"
label = "pid-tiny"
[space.kp]
low = 0.01
high = 1.0
log = true
[space.ki]
low = 0.1
high = 20.0
log = true
[search]
sampler = "{sampler}"
startup_trials = 3
seed = 7
heartbeat_s = 1
"""


@pytest.fixture
def tiny_definition(tmp_path: Path) -> Path:
    """A two-case, 1 s protocol tuning the PID's kp and ki."""
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(duration_s=1.0, sampler="tpe"))
    return path


def _pg_bindir() -> Path | None:
    for cand in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True):
        if Path(cand, "initdb").exists() and Path(cand, "pg_ctl").exists():
            return Path(cand)
    found = shutil.which("initdb")
    return Path(found).resolve().parent if found and shutil.which("pg_ctl") else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _as_pg_user(cmd: list[str]) -> list[str]:
    """Run ``cmd`` as the cluster's owner: PostgreSQL refuses to run as root."""
    if os.geteuid() != 0:
        return cmd
    try:
        pwd.getpwnam(PG_USER)
    except KeyError:
        subprocess.run(
            ["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", PG_USER],
            check=True,
        )
    return ["runuser", "-u", PG_USER, "--", *cmd]


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    """``postgresql://postgres@127.0.0.1:PORT/needlebot_test`` on a throwaway cluster."""
    bindir = _pg_bindir()
    if bindir is None:
        msg = "PostgreSQL server binaries (initdb, pg_ctl) not found: apt-get install postgresql"
        if os.environ.get("CI"):
            pytest.fail(msg + " (CI must have them)")
        pytest.skip(msg)
    base = Path(tempfile.mkdtemp(prefix="needlebot-pg-"))
    if os.geteuid() == 0:
        _as_pg_user(["true"])  # creates the user if missing
        shutil.chown(base, user=PG_USER)
    data, port = base / "data", _free_port()

    def run(*cmd: str) -> None:
        subprocess.run(_as_pg_user(list(cmd)), check=True, capture_output=True, cwd=base)

    run(str(bindir / "initdb"), "-D", str(data), "-U", "postgres", "--auth=trust", "--no-sync")
    options = f"-h 127.0.0.1 -p {port} -k {base} -c fsync=off -c max_connections=50"
    run(
        str(bindir / "pg_ctl"),
        "-D",
        str(data),
        "-o",
        options,
        "-l",
        str(base / "log"),
        "-w",
        "start",
    )
    try:
        run(
            str(bindir / "createdb"),
            "-h",
            "127.0.0.1",
            "-p",
            str(port),
            "-U",
            "postgres",
            "needlebot_test",
        )
        yield f"postgresql://postgres@127.0.0.1:{port}/needlebot_test"
    finally:
        subprocess.run(
            _as_pg_user([str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "-w", "stop"]),
            capture_output=True,
            cwd=base,
        )
        shutil.rmtree(base, ignore_errors=True)
