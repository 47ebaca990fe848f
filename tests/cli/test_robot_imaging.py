"""``needlebot robot``'s imaging options: a setting without ``--imaging``, or out of range, is
refused in one line naming the option (exit 2) before any socket or physics."""

from __future__ import annotations

import pytest

from tests.cli.conftest import cli, one_line_error


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["--imaging-period-s", "0.5"], ["--imaging-period-s needs --imaging"]),
        (["--imaging-source", "ct"], ["--imaging-source needs --imaging"]),
        (["--imaging", "--imaging-period-s", "0"], ["--imaging-period-s = 0", "> 0"]),
        (["--imaging", "--imaging-delay-s", "2"], ["--imaging-delay-s = 2", "0..1 s"]),
        (["--imaging", "--imaging-noise-um", "5000"], ["--imaging-noise-um = 5000"]),
        (["--imaging", "--imaging-delay-s", "soon"], ["--imaging-delay-s must be a number"]),
    ],
)
def test_bad_imaging_options_are_refused(argv, needles, tmp_path):
    proc = cli("robot", "--listen", "127.0.0.1:0", "--duration-s", "1", *argv, cwd=tmp_path)
    one_line_error(proc, 2, *needles)
    assert "listening" not in proc.stdout
