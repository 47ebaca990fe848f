"""A full disk during ``experiment`` (a real, small tmpfs filled up): exit 1 with one line saying
the disk is full, no temporary or half-written file left, the finished results untouched, and a
rerun after space is freed resumes (the stored case is not run again)."""

from __future__ import annotations

import json

import pytest

from tests.cli.conftest import cli, fill

SMALL = """
name = "small"
delays_ms = [0, 50]
jobs = 1
[loop]
duration_s = 0.3
[[controllers]]
label = "pid"
"""


@pytest.mark.slow
def test_a_full_disk_is_one_line_and_the_rerun_resumes(small_disk, tmp_path):
    definition = tmp_path / "small.toml"
    definition.write_text(SMALL)
    out = small_disk / "out"
    args = ("experiment", str(definition), "--out", str(out), "--no-video", "--quiet")
    first = cli(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    kept = (out / "runs" / "pid_0ms.json").read_bytes()
    for path in (out / "runs").glob("pid_50ms.*"):
        path.unlink()
    filler = fill(small_disk)

    full = cli(*args, cwd=tmp_path)
    lines = [line for line in full.stderr.strip().splitlines() if "error" in line]
    assert full.returncode == 1, full.stderr
    assert "Traceback" not in full.stderr
    assert len(lines) == 1, full.stderr
    assert "the disk is full" in lines[0] and "resumes" in lines[0], full.stderr
    assert [p.name for p in out.rglob(".*tmp*")] == []  # no temporary file left
    for path in out.rglob("*.json"):  # nothing half-written: every file there is whole
        json.loads(path.read_text())
    assert (out / "runs" / "pid_0ms.json").read_bytes() == kept
    # the report is rewritten on every run (its old files are removed first), so the disk
    # filled up while writing it (figures, tables) or the new case's result
    ran = "1 run" if (out / "runs" / "pid_50ms.json").exists() else "0 run"

    filler.unlink()
    again = cli(*args, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "2 resumed" in again.stderr or "1 run, 1 resumed" in again.stderr, (ran, again.stderr)
    assert (out / "results.json").exists()
    assert (out / "runs" / "pid_0ms.json").read_bytes() == kept
    assert (out / "runs" / "pid_50ms.json").exists()
