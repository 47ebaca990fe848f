"""A CLI that starts at once: the parser imports no heavy module (numpy, MuJoCo, SciPy, Optuna,
matplotlib), so ``needlebot --help`` and every ``COMMAND --help`` work even with a MUJOCO_GL
that MuJoCo refuses; the defaults the parser repeats agree with the settings they stand for."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from needlebot.cli import COMMANDS
from tests.cli.conftest import REPO, cli

HEAVY = ("numpy", "mujoco", "scipy", "optuna", "matplotlib", "trimesh", "filterpy")


def test_the_parser_imports_no_heavy_module():
    code = (
        "import json, sys\n"
        "from needlebot.cli import build_parser\n"
        "build_parser()\n"
        "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True
    )
    loaded = set(json.loads(done.stdout))
    assert not loaded & set(HEAVY), loaded & set(HEAVY)


@pytest.mark.parametrize("command", ["", *COMMANDS])
def test_help_works_with_a_mujoco_gl_mujoco_refuses(command, tmp_path):
    proc = cli(*([command] if command else []), "--help", cwd=tmp_path, env={"MUJOCO_GL": "bogus"})
    assert proc.returncode == 0, proc.stderr
    assert "usage: needlebot" in proc.stdout and proc.stderr == ""


def test_the_repeated_defaults_agree_with_the_settings():
    from needlebot.bench.suite import BenchParams
    from needlebot.cli import bench, identify, render, workspace
    from needlebot.identification.excitation import SIGNAL_KINDS
    from needlebot.identification.pipeline import IdentificationParams
    from needlebot.render import RenderSettings, VideoSettings
    from needlebot.workspace import MAX_SAMPLES, MIN_SAMPLES

    assert (bench.DEFAULT_STEPS, bench.DEFAULT_NAIVE_STEPS) == (
        BenchParams().steps,
        BenchParams().naive_steps,
    )
    assert identify.SIGNAL_KINDS == SIGNAL_KINDS
    assert identify.DEFAULT_SIGNAL == IdentificationParams().signal
    assert identify.DEFAULT_DURATION_S == IdentificationParams().duration_s
    r = RenderSettings()
    assert (render.DEFAULT_WIDTH_PX, render.DEFAULT_HEIGHT_PX, render.DEFAULT_CAMERA) == (
        r.width,
        r.height,
        r.camera,
    )
    assert render.DEFAULT_FPS == VideoSettings().fps
    assert (workspace.MIN_SAMPLES, workspace.MAX_SAMPLES) == (MIN_SAMPLES, MAX_SAMPLES)


def test_a_bad_argument_is_one_line(tmp_path):
    proc = cli("render", "--width", "7", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "needlebot render: error: argument --width: must be an even number of pixels in "
        "2..4096, got 7 (see needlebot render --help)"
    ]
