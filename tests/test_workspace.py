"""The tip workspace: sampling limits, the plot and ``needlebot workspace``'s --out/--samples."""

from __future__ import annotations

import json

import numpy as np
import pytest

from needlebot.cli import main
from needlebot.core.errors import UserError
from needlebot.kinematics import Geometry
from needlebot.workspace import MAX_SAMPLES, plot_workspace, sample_workspace


def test_sample_limits_name_the_bounds() -> None:
    with pytest.raises(UserError, match="16..2,000,000"):
        sample_workspace(Geometry(), n_samples=15)
    with pytest.raises(UserError, match="got 100,000,000,000"):
        sample_workspace(Geometry(), n_samples=10**11)
    ws = sample_workspace(Geometry(), n_samples=200)
    assert ws.tips.shape == (200, 3) and ws.hull.is_watertight
    # the 16 corners of the travel box are in the sample, so the hull reaches the extremes
    assert np.allclose(np.abs(ws.q[:16]), Geometry().q_max)


def test_plot_is_a_png_written_atomically(tmp_path) -> None:
    ws = sample_workspace(Geometry(), n_samples=300)
    out = plot_workspace(ws, tmp_path / "sub" / "ws.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in out.parent.iterdir()] == ["ws.png"]
    with pytest.raises(UserError, match=r"\.png"):
        plot_workspace(ws, tmp_path / "ws")


def test_command_out_is_the_png_path_and_says_so(tmp_path, capsys) -> None:
    out = tmp_path / "w.png"
    assert main(["workspace", "--samples", "2e2", "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["png"] == str(out) and out.exists() and printed["samples"] == 200
    assert main(["workspace", "--samples", "200", "--out", str(tmp_path)]) == 2
    assert "got the folder" in capsys.readouterr().err
    assert main(["workspace", "--samples", "200", "--out", str(tmp_path / "plot")]) == 2
    assert "must end in .png" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.png"]


@pytest.mark.parametrize("samples", ["1e11", str(MAX_SAMPLES + 1), "12.5", "many"])
def test_command_refuses_bad_sample_counts(samples: str, tmp_path, capsys) -> None:
    assert main(["workspace", "--samples", samples, "--out", str(tmp_path / "w.png")]) == 2
    err = capsys.readouterr().err
    assert "--samples" in err and (samples in err or "whole number" in err)
    assert not list(tmp_path.iterdir())
