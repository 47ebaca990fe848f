"""Rendering limits and the GL environment: a MUJOCO_GL MuJoCo refuses is refused by what
renders and ignored (with a warning on stderr) by what does not; glx without a display; frame
sizes and durations beyond the limits. Each fails before any frame, in one line."""

from __future__ import annotations

import pytest

from tests.cli.conftest import cli, files_under, one_line_error


def test_a_bogus_mujoco_gl_is_refused_by_render(tmp_path):
    proc = cli("render", "--out", str(tmp_path / "r.mp4"), cwd=tmp_path, env={"MUJOCO_GL": "bogus"})
    one_line_error(proc, 2, "MUJOCO_GL='bogus'", "egl")
    assert files_under(tmp_path) == []


def test_a_bogus_mujoco_gl_is_refused_by_reach_video(tmp_path):
    proc = cli(
        "reach",
        "--tip-mm=2,0,-50",
        "--controller",
        "pid",
        "--video",
        str(tmp_path / "r.mp4"),
        cwd=tmp_path,
        env={"MUJOCO_GL": "bogus"},
    )
    one_line_error(proc, 2, "MUJOCO_GL='bogus'")


def test_a_bogus_mujoco_gl_is_ignored_with_a_warning_by_what_does_not_render(tmp_path):
    """The reach imports MuJoCo for the physics: it runs, and says on stderr that it ignored
    the variable; stdout has only the results."""
    proc = cli(
        "reach",
        "--tip-mm=2,0,-50",
        "--controller",
        "pid",
        "--duration-s",
        "0.1",
        "--json",
        cwd=tmp_path,
        env={"MUJOCO_GL": "bogus"},
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "warning: ignoring MUJOCO_GL='bogus' (not an OpenGL back end MuJoCo knows; this "
        "command does not render)"
    ]
    assert proc.stdout.lstrip().startswith("{")


def test_glx_without_a_display_is_refused_up_front(tmp_path):
    env = {"MUJOCO_GL": "glx", "DISPLAY": "", "WAYLAND_DISPLAY": ""}
    proc = cli("render", "--out", str(tmp_path / "r.mp4"), cwd=tmp_path, env=env)
    one_line_error(proc, 2, "MUJOCO_GL=glx needs a display", "DISPLAY")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--width", "100000", "--height", "100000"], "--width"),
        (["--height", "100000"], "--height"),
        (["--duration-s", "1e13"], "--duration-s"),
        (["--duration-s", "nan"], "--duration-s"),
        (["--fps", "1e9"], "--fps"),
    ],
)
def test_render_numbers_beyond_the_limits(args, needle, tmp_path):
    proc = cli("render", "--out", str(tmp_path / "r.mp4"), *args, cwd=tmp_path)
    one_line_error(proc, 2, needle)
    assert files_under(tmp_path) == []
