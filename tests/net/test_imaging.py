"""The imaging measurement over UDP: the robot takes a tip image every imaging period of its own
clock and sends it after the imaging delay, with the simulated loop's seeded noise; the
controller hands each new image to its controller as ``Measurement.tip_m``; malformed and
foreign images are counted and dropped. In-process (no pacing) first, then with the robot as a
real process."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from needlebot.loop.params import ImagingParams
from needlebot.net.controller import ControllerParams, NetController
from needlebot.net.imaging import RobotImaging
from needlebot.net.robot import Robot, RobotParams
from needlebot.net.run import spawn_robot, stop_robot
from needlebot.net.udp import bind_udp, receive_all
from needlebot.net.wire import Hello, Image, PacketType, decode, encode
from needlebot.plant import Plant

NOISE_M = 0.2e-3
IMAGING = ImagingParams(enabled=True, period_s=0.1, delay_s=0.05, noise_m=NOISE_M)


class TipRecorder:
    """Open loop along the reference; keeps every ``Measurement.tip_m`` it is given (the
    smallest controller that uses the imaging measurement)."""

    name = "tip-recorder"
    preview_steps = 1

    def __init__(self, m_per_rad: float) -> None:
        self.m_per_rad = m_per_rad
        self.tips: list[tuple[float, np.ndarray | None]] = []

    def reset(self, measurement, u0_rad) -> None:
        pass

    def step(self, measurement, reference_m):
        self.tips.append((measurement.time_s, measurement.tip_m))
        return reference_m[0] / self.m_per_rad

    def stats(self) -> dict:
        return {}


def _serve_in_process(seed: int, steps: int) -> list[tuple]:
    """A robot with imaging, a session from a local socket, ``steps`` physics steps done as if
    each were due; every datagram the peer got, decoded."""
    peer = bind_udp("127.0.0.1", 0)
    robot = Robot(RobotParams(port=0, realtime=False, seed=seed, imaging=IMAGING))
    try:
        addr = peer.getsockname()
        hello = encode(PacketType.HELLO, 7, 0, 0.0, Hello(robot.plant.blocks_m(), 0.01))
        robot._handle(hello, addr, 10.0)
        robot._handle(encode(PacketType.IMAGE, 7, 0, 0.0, Image(1.0, np.zeros(3))), addr, 10.0)
        assert robot.guard.dropped == {"foreign": 1}  # an image does not travel to the robot
        for _ in range(steps):
            robot._step_due(robot.t0 + robot.steps * robot.dt)
        got = [decode(data) for data, _, _ in receive_all(peer)]
    finally:
        robot.sock.close()
        peer.close()
    return got


def test_the_robot_sends_an_image_every_period_after_the_delay():
    got = _serve_in_process(seed=3, steps=1000)  # 1 s of physics
    images = [(h, b) for h, b in got if h.type == PacketType.IMAGE]
    tips = {round(h.sent_s, 9): b.tip_m for h, b in got if h.type == PacketType.MEASUREMENT}
    assert [h.seq for h, _ in images] == list(range(10))  # 0, 0.1, .. 0.9 s; 0.95 s the last
    captured = np.array([b.captured_s for _, b in images])
    np.testing.assert_allclose(np.diff(captured), 0.1, atol=1e-9)
    np.testing.assert_allclose([h.sent_s for h, _ in images] - captured, 0.05, atol=1e-9)
    assert captured[0] == 10.0  # the session's first step
    # each image is the physics tip the robot measured at its capture, plus the noise
    err = np.array([b.tip_m - tips[round(b.captured_s, 9)] for _, b in images])
    assert 0.5 * NOISE_M < err.std() < 1.6 * NOISE_M and np.abs(err).max() < 5 * NOISE_M
    again = [b.tip_m for h, b in _serve_in_process(3, 200) if h.type == PacketType.IMAGE]
    other = [b.tip_m for h, b in _serve_in_process(4, 200) if h.type == PacketType.IMAGE]
    np.testing.assert_array_equal(again[0], images[0][1].tip_m)  # seeded
    assert not np.array_equal(other[0], again[0])


def test_a_ct_image_is_reconstructed_off_the_physics_and_sent_when_ready():
    """The CT source (tens of ms an image) runs in the scanner's thread; the image is sent at
    its due step or, when still being reconstructed, at the first step after it is ready."""
    params = ImagingParams(enabled=True, source="ct", period_s=0.1, delay_s=0.0)
    scanner = RobotImaging(params, 1e-3, seed=0)
    plant = Plant()
    tip = plant.tip_m()
    try:
        assert scanner.captures(0) and not scanner.captures(1)
        scanner.capture(0, 1.0, tip, plant.blocks_m())
        got, step, deadline = [], 0, time.monotonic() + 60.0
        while not got and time.monotonic() < deadline:
            got = scanner.due(step)
            if not got:
                assert scanner.next_step(step) == step + 1  # looked for at every step
                step += 1
                time.sleep(1e-3)
        assert len(got) == 1 and got[0].captured_s == 1.0
        assert np.linalg.norm(got[0].tip_m - tip) < 0.5e-3  # found in the image
        assert scanner.next_step(step) == (step // 100 + 1) * 100  # none held: the next capture
    finally:
        scanner.close()


def test_the_controller_hands_each_new_image_on_once_and_drops_bad_ones():
    net = NetController(TipRecorder(1.0), np.zeros((1, 4)), ControllerParams(("127.0.0.1", 9)), 1.0)
    try:
        net.running = True
        robot = net.robot

        def image(seq: int, tip, session: int = net.session) -> bytes:
            return encode(PacketType.IMAGE, session, seq, 2.0, Image(1.0, np.asarray(tip)))

        assert net.images.take(0.0) is None
        net._handle(image(0, [1e-3, 2e-3, 3e-3]), robot, 2.0)
        net._handle(image(1, [4e-3, 5e-3, 6e-3]), robot, 2.0)
        net._handle(image(1, [4e-3, 5e-3, 6e-3]), robot, 2.0)  # a duplicate
        np.testing.assert_array_equal(net.images.take(0.01), [4e-3, 5e-3, 6e-3])  # the newest
        assert net.images.take(0.02) is None  # nothing new
        net._handle(image(2, [0.0, np.nan, 0.0]), robot, 2.0)
        net._handle(image(3, [0.0, 0.0, 0.0])[:-2], robot, 2.0)
        net._handle(image(4, [0.0, 0.0, 0.0], session=net.session ^ 1), robot, 2.0)
        net._handle(image(5, [0.0, 0.0, 0.0]), ("127.0.0.1", 10), 2.0)
        assert net.images.take(0.03) is None
        counts = net.guard.counts()
        assert counts["malformed"] == 2 and counts["dropped"] == {
            "duplicate": 1, "malformed_value": 1, "malformed_truncated": 1, "foreign": 2,
        }  # fmt: skip
        summary = net.images.summary()
        assert (summary["received"], summary["handed"], summary["lost"]) == (2, 1, 0)
    finally:
        net.sock.close()


@pytest.mark.slow
def test_over_udp_a_controller_gets_the_images_at_their_period(model_cache):
    """The robot as a real process (imaging every 0.1 s, 0.05 s late, 0.2 mm noise); the
    controller in this process, moving the needle by 3 mm; three bad images sent to it as the
    run starts are counted malformed."""
    plant = Plant()
    q0 = plant.blocks_m()
    n = 201  # 2 s at 0.01 s
    ramp = np.clip(np.arange(n + 10) / 100.0, 0.0, 1.0)[:, None]
    ref = q0 + 3e-3 * ramp * np.array([1.0, 0.0, 1.0, 0.0])
    proc, address = spawn_robot(
        ["--imaging", "--imaging-period-s", "0.1", "--imaging-delay-s", "0.05",
         "--imaging-noise-um", "200", "--seed", "5", "--no-realtime"], 120.0,
    )  # fmt: skip
    ctrl = TipRecorder(plant.m_per_rad)
    params = ControllerParams(address, duration_s=2.0, realtime=False)
    net = NetController(ctrl, ref, params, plant.m_per_rad, q0)
    bad_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def inject() -> None:
        good = encode(PacketType.IMAGE, net.session, 99, 0.0, Image(0.0, np.zeros(3)))
        nan = encode(PacketType.IMAGE, net.session, 98, 0.0, Image(0.0, np.full(3, np.nan)))
        flipped = bytearray(good)
        flipped[-8] ^= 1
        for data in (good[:-3], nan, bytes(flipped)):
            bad_sock.sendto(data, ("127.0.0.1", net.sock.getsockname()[1]))

    try:
        out = net.run(on_start=inject)
    finally:
        bad_sock.close()
        robot = stop_robot(proc)
    assert out["stopped_early"] is None
    assert out["packets"]["malformed"] == 3, out["packets"]
    assert robot["images_captured"] >= 20
    handed = [(t, tip) for t, tip in ctrl.tips if tip is not None and 0.0 <= t <= 2.0]
    assert abs(len(handed) - 20) <= 1, [t for t, _ in handed]
    times = np.array([t for t, _ in handed])
    assert np.median(np.diff(times)) == pytest.approx(0.1, abs=0.011)
    img = net.images.array()
    assert out["imaging"]["lost"] == 0 and out["imaging"]["received"] == len(img)
    # held back the delay: capture to arrival at least 0.05 s (less the clock estimate's error,
    # well under a millisecond on the loopback), and in the median not much more
    age = img[:, 2] - img[:, 0]
    assert age.min() > 0.05 - 3e-3 and np.median(age) < 0.05 + 0.02, age
    # the images the controller got are the robot's physics tip at their capture, plus noise
    physics = {round(row[1], 9): row[6:9] for row in net.record.rx_array()}
    by_capture = {round(row[1], 9): row[4:7] for row in img}
    pairs = [(by_capture[k], physics[k]) for k in by_capture if k in physics]
    assert len(pairs) >= 18
    err = np.array([a - b for a, b in pairs])
    assert 0.5 * NOISE_M < err.std() < 1.6 * NOISE_M and np.abs(err).max() < 5 * NOISE_M
    seen = np.array([b for _, b in pairs])
    assert np.ptp(seen[:, 0]) > 1e-3  # the needle moved between images
    handed_tips = {tuple(tip) for _, tip in handed}
    assert handed_tips <= {tuple(row[4:7]) for row in img}


@pytest.mark.slow
def test_the_commands_report_the_imaging(model_cache):
    """``needlebot robot --imaging`` and ``needlebot controller --json``: the images counted in
    the controller's summary; without ``--imaging`` none."""
    for flags, expected in ((["--imaging", "--imaging-period-s", "0.2"], 10), ([], 0)):
        robot, (host, port) = spawn_robot(flags, 120.0)
        ctrl = subprocess.Popen(
            [sys.executable, "-m", "needlebot", "controller", "--robot", f"{host}:{port}",
             "--controller", "pid", "--tip-mm=26,-14,-43", "--json", "--duration-s", "2"],
            env=dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2])),
            text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )  # fmt: skip
        try:
            out, err = ctrl.communicate(timeout=120)
        finally:
            if ctrl.poll() is None:
                ctrl.kill()
            summary = stop_robot(robot)
        assert ctrl.returncode == 0, err
        res = json.loads(out.strip().splitlines()[-1])
        assert abs(res["imaging"]["handed"] - expected) <= 1, res["imaging"]
        assert res["imaging"]["received"] >= res["imaging"]["handed"]
        assert (summary["images_captured"] > 0) == (expected > 0)
        assert res["error_m"] <= 0.05e-3
