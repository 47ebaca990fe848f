"""A real server (the in-process robot, paced to real time) on a free port of 127.0.0.1, and
helpers for the clients that talk to it over TCP."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from pyigtl import StringMessage

from needlebot.igtl import frames
from needlebot.igtl.calibration import EXAMPLE_TIP_ROBOT_MM, example_robot_to_lps_mm
from needlebot.igtl.client import IgtlClient, named
from needlebot.igtl.phases import Workphases
from needlebot.igtl.robot import RealTimeRobot, make_robot
from needlebot.igtl.server import IgtlServer, ServerParams


@dataclass
class Served:
    robot: RealTimeRobot
    phases: Workphases
    server: IgtlServer

    @property
    def port(self) -> int:
        return self.server.address[1]

    def client(self) -> IgtlClient:
        return IgtlClient("127.0.0.1", self.port)


@pytest.fixture()
def served() -> Iterator[Served]:
    robot = make_robot("pid")
    phases = Workphases(robot)
    server = IgtlServer(phases, ServerParams(port=0))
    robot.start()
    server.start()
    try:
        yield Served(robot, phases, server)
    finally:
        server.close()
        robot.close()


@pytest.fixture()
def robot_to_ras() -> np.ndarray:
    return frames.lps_to_ras_matrix(example_robot_to_lps_mm())


@pytest.fixture()
def target_ras(robot_to_ras: np.ndarray) -> np.ndarray:
    return frames.apply(robot_to_ras, EXAMPLE_TIP_ROBOT_MM)


def command(client: IgtlClient, query: int, phase: str, timeout_s: float = 5.0):
    """Send CMD_<query> ``phase``; the first reply: the ACK (a StringMessage) or a STATUS named
    after the phase (a refusal)."""
    start = client.mark()
    ack = f"ACK_{query:04d}"
    client.send(StringMessage(phase, device_name=f"CMD_{query:04d}"))
    return client.wait_for(
        lambda m: m.device_name == ack or (m.message_type == "STATUS" and m.device_name == phase),
        timeout_s,
        start,
    ).message


def status_after(client: IgtlClient, device: str, start: int, timeout_s: float = 5.0):
    return client.wait_for(named(device, "STATUS"), timeout_s, start).message
