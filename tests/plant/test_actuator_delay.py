"""The loop's command delay agrees with MuJoCo's own actuator delay (``delay``/``nsample``)."""

import mujoco
import numpy as np
import pytest

from needlebot.controllers.base import Measurement
from needlebot.loop import LoopParams, run_loop
from needlebot.plant import MODEL_PATH, Plant


class _Step:
    """Holds the start, then from ``t_step_s`` on commands the motor angles of ``q_m``."""

    name = "step"
    preview_steps = 1

    def __init__(self, q_m: np.ndarray, m_per_rad: float, t_step_s: float) -> None:
        self._u = np.asarray(q_m) / m_per_rad
        self._t = t_step_s

    def reset(self, measurement: Measurement, u0: np.ndarray) -> None:
        self._u0 = u0.copy()

    def step(self, measurement: Measurement, reference: np.ndarray) -> np.ndarray:
        return self._u if measurement.time_s >= self._t - 1e-9 else self._u0

    def stats(self) -> dict:
        return {}


def _delayed_model(tmp_path, delay_s: float, dt: float) -> str:
    """The robot's MJCF with every motor actuator delayed by ``delay_s`` in MuJoCo itself."""
    text = MODEL_PATH.read_text()
    assert text.count('<position name="motor_') == 4
    attrs = f'nsample="{int(round(delay_s / dt))}" delay="{delay_s!r}"'
    text = text.replace('<position name="motor_', f'<position {attrs} name="motor_')
    (tmp_path / "meshes").symlink_to(MODEL_PATH.parent / "meshes")
    path = tmp_path / "delayed.xml"
    path.write_text(text)
    return str(path)


def _blocks(plant: Plant, delay_ms: float) -> np.ndarray:
    q = np.array([0.004, -0.003, 0.002, 0.001])
    params = LoopParams(ts_s=0.01, duration_s=0.5, command_delay_ms=delay_ms)
    log = run_loop(plant, _Step(q, plant.m_per_rad, 0.05), np.zeros((51, 4)), params)
    return log.blocks_m


@pytest.mark.parametrize("delay_ms", [30, 250])
def test_loop_delay_matches_mujoco_actuator_delay(tmp_path, delay_ms):
    assert int(mujoco.__version__.split(".")[0]) >= 4  # actuator delay is a MuJoCo 4 feature
    dt = Plant().timestep_s
    delayed = Plant(model_path=_delayed_model(tmp_path, delay_ms * 1e-3, dt))
    assert np.allclose(delayed.model.actuator_delay[:4], delay_ms * 1e-3)  # the servos
    assert np.allclose(delayed.model.actuator_delay[4:], 0.0)  # the back-EMF terms (drive limits)
    ours = _blocks(Plant(), delay_ms)
    theirs = _blocks(delayed, 0)
    assert np.abs(ours).max() > 1e-3  # the step did happen within the run
    np.testing.assert_allclose(theirs, ours, rtol=0, atol=1e-9)
    # one physics step of difference is visible: the comparison resolves the delay to 1 ms
    off_by_one = _blocks(Plant(), delay_ms + 1)
    assert np.abs(off_by_one - theirs).max() > 1e-5
