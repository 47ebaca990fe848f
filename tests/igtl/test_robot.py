"""The real-time robot's loop, stepped by hand (no wall clock): renewal at rest, a link."""

from __future__ import annotations

import numpy as np

from needlebot.igtl.robot import make_robot


def _reach(robot, tip_m: np.ndarray, ticks: int) -> float:
    q = robot.geometry.inverse(tip_m)
    robot.move_to(q, tip_m)
    for _ in range(ticks):
        robot.tick()
    return float(np.linalg.norm(robot.latest().tip_m - tip_m))


def test_the_loop_is_renewed_at_rest_without_a_jump() -> None:
    robot = make_robot("pid", run_s=2.0)
    tip = np.array([1e-3, -1e-3, -50e-3])  # a vertical needle: 1 mm of block travel
    assert _reach(robot, tip, 150) < 1e-4  # a 0.2 s move, then at rest
    loop_before = robot.stepper.loop
    before = robot.latest().tip_m
    for _ in range(60):  # past half the run, at rest: renewed
        robot.tick()
    assert robot.stepper.loop is not loop_before
    assert robot.stepper.renewals == 0  # never forced mid-motion
    assert np.linalg.norm(robot.latest().tip_m - before) < 1e-6
    assert _reach(robot, np.array([-0.5e-3, 0.5e-3, -50e-3]), 100) < 1e-4  # and it still moves


def test_a_move_over_a_link_reaches_the_target() -> None:
    robot = make_robot("pid", link="lan")
    tip = np.array([3e-3, 2e-3, -48e-3])
    assert _reach(robot, tip, 500) < 1e-4
    assert robot.stepper.params.link is not None
