"""Unwritable outputs are refused before any work: a read-only filesystem, a path whose parent is
a file, a path that is a folder, a FIFO. Exit 2, one line naming the option and the path, no
traceback, nothing written."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.cli.conftest import cli, files_under, one_line_error

TUNE = """
name = "t"
trials = 1
[protocol]
delays_ms = [0]
[protocol.loop]
duration_s = 0.2
lead_in_s = 0.0
[controller]
name = "pid"
[space.kp]
low = 0.01
high = 1.0
"""

#: (argument list with OUT for the output path, the option named, an ending the path needs)
COMMANDS = [
    (["reach", "--tip-mm=2,0,-50", "--controller", "pid", "--log", "OUT"], "--log", ".npz"),
    (["reach", "--tip-mm=2,0,-50", "--controller", "pid", "--video", "OUT"], "--video", ".mp4"),
    (["workspace", "--samples", "100", "--out", "OUT"], "--out", ".png"),
    (["render", "--duration-s", "0.1", "--out", "OUT"], "--out", ".mp4"),
]
IDS = ["reach-log", "reach-video", "workspace", "render"]


def _args(template: list[str], out: Path) -> list[str]:
    return [str(out) if a == "OUT" else a for a in template]


@pytest.mark.parametrize(("template", "option", "suffix"), COMMANDS, ids=IDS)
def test_an_output_file_whose_parent_is_a_file(template, option, suffix, tmp_path):
    (tmp_path / "afile").write_text("x")
    out = tmp_path / "afile" / f"x{suffix}"
    proc = cli(*_args(template, out), cwd=tmp_path)
    one_line_error(proc, 2, option, "is a file")
    assert files_under(tmp_path) == ["afile"]


@pytest.mark.parametrize(("template", "option", "suffix"), COMMANDS, ids=IDS)
def test_an_output_file_that_is_a_folder(template, option, suffix, tmp_path):
    out = tmp_path / f"folder{suffix}"
    out.mkdir()
    proc = cli(*_args(template, out), cwd=tmp_path)
    one_line_error(proc, 2, option, "folder")
    assert files_under(tmp_path) == []


@pytest.mark.parametrize(("template", "option", "suffix"), COMMANDS, ids=IDS)
def test_an_output_file_on_a_read_only_filesystem(template, option, suffix, readonly_dir, tmp_path):
    proc = cli(*_args(template, readonly_dir / "sub" / f"x{suffix}"), cwd=tmp_path)
    one_line_error(proc, 2, option, "read-only")


def test_an_output_fifo_is_not_a_regular_file(tmp_path):
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    proc = cli("reach", "--tip-mm=2,0,-50", "--controller", "pid", "--log", str(fifo), cwd=tmp_path)
    one_line_error(proc, 2, "--log", "not a regular file")


@pytest.mark.parametrize("where", ["parent-file", "read-only"])
def test_tune_out_unwritable(where, tmp_path, request):
    definition = tmp_path / "t.toml"
    definition.write_text(TUNE)
    if where == "parent-file":
        (tmp_path / "afile").write_text("x")
        out, needle = tmp_path / "afile" / "out", "is a file"
    else:
        out, needle = request.getfixturevalue("readonly_dir") / "out", "read-only"
    proc = cli("tune", str(definition), "--out", str(out), "--quiet", cwd=tmp_path)
    one_line_error(proc, 2, "--out", needle)
    assert [f for f in files_under(tmp_path) if f != "afile"] == ["t.toml"]


def test_identify_out_on_a_read_only_filesystem(readonly_dir, tmp_path):
    proc = cli("identify", "--out", str(readonly_dir / "id"), cwd=tmp_path)
    one_line_error(proc, 2, "--out", "read-only")


def test_experiment_out_on_a_read_only_filesystem(readonly_dir, tmp_path):
    proc = cli("experiment", "step_reach", "--out", str(readonly_dir / "x"), cwd=tmp_path)
    one_line_error(proc, 2, "--out", "read-only")
