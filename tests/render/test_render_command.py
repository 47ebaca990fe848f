"""``needlebot render``: the scripted sweep through run_loop with the open-loop controller."""

from __future__ import annotations

import imageio
import numpy as np
import pytest

from needlebot.cli import main
from needlebot.cli.render import SweepPath, plan_sweep
from needlebot.core.errors import UserError
from needlebot.kinematics import Geometry


def test_sweep_plan_is_reachable_smooth_and_returns_home() -> None:
    g, path = Geometry(), SweepPath()
    t, tips, q = plan_sweep(path, g, duration_s=6.0, ts_s=0.01)
    assert len(t) == len(tips) == len(q) == 601
    assert np.allclose(g.forward(q), tips, atol=1e-9)
    assert np.all(np.abs(q) <= g.q_max + 1e-12)
    # No jump between branches of the inverse: joint steps stay far below a millimetre.
    assert np.abs(np.diff(q, axis=0)).max() < 0.5e-3
    assert np.allclose(tips[0], [0, 0, -g.h]) and np.allclose(tips[-1], [0, 0, -g.h], atol=1e-12)
    assert np.hypot(tips[:, 0], tips[:, 1]).max() == pytest.approx(path.radius_m, rel=1e-3)
    assert tips[:, 2].max() == pytest.approx(-g.h + path.lift_m, rel=1e-3)
    with pytest.raises(UserError, match="duration_s"):
        plan_sweep(path, g, duration_s=0.0)


@pytest.mark.gl
def test_render_command_writes_mp4_and_png(backend, tmp_path, capsys) -> None:
    out = tmp_path / "demo.mp4"
    args = ["render", "--out", str(out), "--duration-s", "0.5", "--fps", "20"]
    assert main([*args, "--width", "160", "--height", "120", "--camera", "closeup"]) == 0
    printed = capsys.readouterr().out
    assert str(out) in printed and str(out.with_suffix(".png")) in printed
    assert "camera 'closeup'" in printed and "frames/s" in printed
    with imageio.v2.get_reader(out, format="FFMPEG") as reader:
        assert reader.count_frames() == 11  # frames at 0, 0.05, ..., 0.5 s
    png = imageio.v3.imread(out.with_suffix(".png"))
    assert png.shape == (120 + 60, 160, 3) and png.reshape(-1, 3).std(axis=0).max() > 5.0


@pytest.mark.gl
def test_render_command_bad_input(backend, tmp_path, capsys) -> None:
    assert main(["render", "--out", str(tmp_path / "a.mp4"), "--camera", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown camera 'nope'" in err and "closeup" in err
    assert main(["render", "--out", str(tmp_path / "a.avi")]) == 2
    assert ".mp4" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["render", "--width", "641"])
    assert exit_info.value.code == 2
    assert not list(tmp_path.iterdir())
