"""Running ``needlebot`` as a user does: a subprocess (``sys.executable -m needlebot``) with this
checkout first on the path, and the contract every bad input and fault must keep: the exit
status, one line on stderr naming the problem, no traceback.

``readonly_dir`` and ``small_disk`` mount real tmpfs filesystems (read-only, and a few hundred
kB); they skip where this process may not mount (not root, or no CAP_SYS_ADMIN).
"""

from __future__ import annotations

import os
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def cli(
    *args: str,
    cwd: Path,
    env: dict[str, str] | None = None,
    timeout_s: float = 120.0,
) -> subprocess.CompletedProcess[str]:
    """``needlebot ARGS`` as a subprocess in ``cwd``; stdout and stderr captured."""
    full_env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "needlebot", *args],
        cwd=cwd,
        env=full_env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def one_line_error(proc: subprocess.CompletedProcess[str], status: int, *needles: str) -> str:
    """Assert the contract: exit ``status``, exactly one stderr line, containing every needle,
    and no traceback anywhere; returns the line."""
    err = proc.stderr.strip()
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    assert proc.returncode == status, (proc.returncode, proc.stderr)
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    return err


def files_under(folder: Path) -> list[str]:
    """Every file below ``folder`` (relative paths, hidden ones included), sorted."""
    if not folder.exists():
        return []
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def _mount(target: Path, options: str) -> bool:
    target.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)], capture_output=True
    )
    return done.returncode == 0


def _umount(target: Path) -> None:
    subprocess.run(["umount", str(target)], capture_output=True)


@pytest.fixture()
def readonly_dir(tmp_path: Path) -> Iterator[Path]:
    """A folder on a read-only filesystem (a tmpfs mounted ``ro``)."""
    target = tmp_path / f"ro-{uuid.uuid4().hex[:8]}"
    if not _mount(target, "ro,size=64k"):
        pytest.skip("cannot mount a read-only tmpfs here (needs root)")
    try:
        yield target
    finally:
        _umount(target)


@pytest.fixture()
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A folder on a 4 MiB tmpfs (fill it to make the disk full)."""
    target = tmp_path / f"disk-{uuid.uuid4().hex[:8]}"
    if not _mount(target, "size=4m"):
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield target
    finally:
        _umount(target)


def fill(folder: Path) -> Path:
    """Fill the filesystem of ``folder`` with one file until a write fails; returns the file."""
    filler = folder / "filler.bin"
    block = b"\0" * 65536
    with open(filler, "wb", buffering=0) as fh:
        for chunk in (block, b"\0"):  # then byte by byte: the last partial block may still fit
            try:
                while True:
                    fh.write(chunk)
            except OSError:
                pass
    return filler
