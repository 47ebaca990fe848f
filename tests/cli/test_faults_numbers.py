"""Bad numbers and bad files: each refused before any physics, in one line naming the option or
key and the limit (exit 2), with nothing written."""

from __future__ import annotations

import os
import time

import pytest

from tests.cli.conftest import cli, files_under, one_line_error

SMALL = """
name = "small"
delays_ms = [0]
{extra}
[loop]
duration_s = 0.2
[[controllers]]
label = "{label}"
{settings}
"""


def _experiment(tmp_path, extra="", label="pid", settings=""):
    path = tmp_path / "e.toml"
    path.write_text(SMALL.format(extra=extra, label=label, settings=settings))
    return path


def test_workspace_seed_below_zero(tmp_path):
    proc = cli("workspace", "--seed", "-1", "--out", str(tmp_path / "w.png"), cwd=tmp_path)
    one_line_error(proc, 2, "--seed", "non-negative")
    assert files_under(tmp_path) == []


def test_identify_duration_too_short_names_the_option(tmp_path):
    proc = cli("identify", "--duration", "0.01", "--out", str(tmp_path / "id"), cwd=tmp_path)
    one_line_error(proc, 2, "--duration", "[5, 3600]")
    assert files_under(tmp_path) == []


def test_toml_nested_5000_deep(tmp_path):
    path = _experiment(tmp_path, extra="seeds = " + "[" * 5000 + "]" * 5000)
    proc = cli("experiment", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    one_line_error(proc, 2, "e.toml:4:", "nested deeper than 32")
    assert not (tmp_path / "out").exists()


def test_a_million_seeds_fail_at_once(tmp_path):
    path = _experiment(tmp_path, extra="seeds = [" + ",".join(map(str, range(10**6))) + "]")
    t0 = time.perf_counter()
    proc = cli("experiment", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    one_line_error(proc, 2, "MiB")
    assert time.perf_counter() - t0 < 60.0
    assert not (tmp_path / "out").exists()


def test_seeds_beyond_the_case_limit_fail_before_the_duplicate_check(tmp_path):
    path = _experiment(tmp_path, extra="seeds = [" + ",".join(["1"] * 20_000) + "]")
    proc = cli("experiment", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    one_line_error(proc, 2, "seeds has 20000 entries", "10000 case limit")


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_fifo_or_device_as_the_experiment_file(kind, tmp_path):
    if kind == "fifo":
        path = tmp_path / "e.toml"
        os.mkfifo(path)
    else:
        path = "/dev/zero"
    proc = cli("experiment", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    one_line_error(proc, 2, str(path), "not a regular file")


def test_an_unknown_qp_back_end_is_found_before_the_identification(tmp_path):
    path = _experiment(tmp_path, label="mpc", settings='[controllers.settings]\nbackend = "nope"')
    out = tmp_path / "out"
    proc = cli("experiment", str(path), "--out", str(out), "--no-video", cwd=tmp_path)
    one_line_error(proc, 2, "settings.backend = 'nope'", "installed")
    assert not out.exists()  # no identification files


def test_an_identification_of_a_billion_seconds(tmp_path):
    path = _experiment(tmp_path, label="mpc", settings="[identification]\nduration_s = 1e9")
    proc = cli("experiment", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    one_line_error(proc, 2, "e.toml:10: identification.duration_s", "3600 s")
    assert not (tmp_path / "out").exists()
