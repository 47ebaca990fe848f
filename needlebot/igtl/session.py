"""The scripted session: what a 3D Slicer user does, as an OpenIGTLink client.

START_UP, PLANNING, CALIBRATION with the robot-to-RAS matrix (CLB_), TARGETING with the target
(TGT_, RAS), MOVE_TO_TARGET, then the CURRENT_POSITION stream until HAS_REACHED_TARGET; the
report gives the final tip and the target in LPS (mm), the error, and the position stream's
rate (Hz, from receipt times) and latency (ms, server stamp to client receipt, median).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field

import numpy as np
from pyigtl import ImageMessage, MessageBase, StringMessage, TransformMessage

from needlebot.core.errors import RunError
from needlebot.igtl import frames
from needlebot.igtl.client import IgtlClient, named
from needlebot.igtl.status import StatusCode, StatusMessage


@dataclass
class SessionReport:
    """What the session measured; positions in LPS (mm)."""

    final_tip_lps_mm: list[float]
    target_lps_mm: list[float]
    error_mm: float
    position_rate_hz: float
    position_latency_ms: float
    positions: int
    move_s: float
    transcript: list[str] = field(default_factory=list)
    confirmation: dict | None = None

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _command(client: IgtlClient, query: int, phase: str, timeout_s: float) -> None:
    start = client.mark()
    ack = f"ACK_{query:04d}"
    client.send(StringMessage(phase, device_name=f"CMD_{query:04d}"))
    reply = client.wait_for(
        lambda m: m.device_name == ack or (m.message_type == "STATUS" and m.device_name == phase),
        timeout_s,
        start,
    ).message
    if isinstance(reply, StatusMessage):
        raise RunError(f"{phase} refused ({reply.code_name}): {reply.status_string}")
    status = client.wait_for(named("CURRENT_STATUS", "STATUS"), timeout_s, start).message
    if status.code != StatusCode.OK:
        raise RunError(f"{phase}: the robot answered {status.code_name}: {status.status_string}")


def _expect_ok(client: IgtlClient, device: str, start: int, timeout_s: float) -> None:
    status = client.wait_for(named(device, "STATUS"), timeout_s, start).message
    assert isinstance(status, StatusMessage)
    if status.code != StatusCode.OK:
        raise RunError(f"{device}: the robot answered {status.code_name}: {status.status_string}")


def run_session(
    host: str,
    port: int,
    robot_to_ras_mm: np.ndarray,
    target_ras_mm: np.ndarray,
    timeout_s: float = 30.0,
    confirmation_s: float = 0.0,
) -> SessionReport:
    """Run the session against the server at ``host:port``; RunError when a step fails.
    ``confirmation_s`` > 0: wait that long after HAS_REACHED_TARGET for IMAGE CONFIRMATION."""
    client = IgtlClient(host, port)
    try:
        for query, phase in enumerate(("START_UP", "PLANNING", "CALIBRATION"), start=1):
            _command(client, query, phase, timeout_s)
        start = client.mark()
        client.send(TransformMessage(robot_to_ras_mm, device_name="CLB_0004"))
        client.wait_for(named("ACK_0004", "TRANSFORM"), timeout_s, start)
        _expect_ok(client, "CALIBRATION", start, timeout_s)
        _command(client, 5, "TARGETING", timeout_s)
        start = client.mark()
        target = np.eye(4)
        target[:3, 3] = target_ras_mm
        client.send(TransformMessage(target, device_name="TGT_0006"))
        _expect_ok(client, "TARGET", start, timeout_s)
        client.wait_for(named("REACHABLE_TARGET", "TRANSFORM"), timeout_s, start)
        move_start = client.mark()
        _command(client, 7, "MOVE_TO_TARGET", timeout_s)
        done = client.wait_for(named("HAS_REACHED_TARGET", "STRING"), timeout_s, move_start)
        positions = [
            r
            for r in client.received[move_start:]
            if r.message.device_name == "CURRENT_POSITION" and r.at_s <= done.at_s
        ]
        scan = None
        if confirmation_s > 0:
            scan = client.wait_for(named("CONFIRMATION"), confirmation_s, move_start).message
    finally:
        client.close()
    if len(positions) < 2:
        raise RunError(f"only {len(positions)} CURRENT_POSITION messages during the move")
    final_ras = np.asarray(positions[-1].message.matrix, dtype=float)[:3, 3]
    arrivals = np.array([r.at_s for r in positions])
    stamps = np.array([r.message.timestamp for r in positions])
    # the stream's rate while the robot moves: every message but the final one (sent on
    # arrival, whenever that falls)
    moving = arrivals[:-1] if len(arrivals) > 2 else arrivals
    rate = (len(moving) - 1) / float(moving[-1] - moving[0])
    return SessionReport(
        final_tip_lps_mm=frames.lps_to_ras_point(final_ras).tolist(),
        target_lps_mm=frames.lps_to_ras_point(target_ras_mm).tolist(),
        error_mm=float(np.linalg.norm(final_ras - np.asarray(target_ras_mm, dtype=float))),
        position_rate_hz=float(rate),
        position_latency_ms=float(np.median(arrivals - stamps) * 1e3),
        positions=len(positions),
        move_s=float(arrivals[-1] - arrivals[0]),
        transcript=list(client.transcript),
        confirmation=None
        if scan is None
        else confirmation_figures(scan, target_ras_mm, positions[-1].message.matrix),
    )


def confirmation_figures(
    scan: MessageBase, target_ras_mm: np.ndarray, pose_ras: np.ndarray
) -> dict:
    """What the confirmation scan shows: its size, and (with ``needlebot.ct``'s needle finder,
    told the needle's direction by the last ``pose_ras`` (4, 4)) the needle tip found in it
    (LPS, mm) and its distance to the target (mm)."""
    if isinstance(scan, StatusMessage):
        raise RunError(f"no confirmation scan: {scan.status_string}")
    assert isinstance(scan, ImageMessage)
    out: dict = {"shape_kji": list(scan.image.shape), "frame": scan.world_coordinate_system}
    toward_lps = frames.lps_to_ras_point(np.asarray(pose_ras, dtype=float)[:3, 2])
    try:
        found = find_tip_lps_mm(scan, toward_lps)
    except RunError as exc:  # the scan holds no needle the finder sees
        out["finder_error"] = str(exc)
        return out
    if found is not None:
        target_lps = frames.lps_to_ras_point(target_ras_mm)
        out["tip_lps_mm"] = found.tolist()
        out["error_mm"] = float(np.linalg.norm(found - target_lps))
    return out


def find_tip_lps_mm(scan: ImageMessage, toward_lps: np.ndarray) -> np.ndarray | None:
    """The needle tip (LPS, mm) in an IMAGE in LPS, by ``needlebot.ct``'s finder (``toward_lps``
    (3,): roughly the way the needle points, hub to tip); None without that package."""
    try:
        grid_mod = importlib.import_module("needlebot.ct.grid")
        confirm = importlib.import_module("needlebot.ct.confirm")
    except ImportError:
        return None
    m = np.asarray(scan.ijk_to_world_matrix, dtype=float)
    spacing = np.linalg.norm(m[:3, :3], axis=0)
    grid = grid_mod.Grid.make(m[:3, 3], m[:3, :3] / spacing, spacing, scan.image.shape)
    volume = grid_mod.Volume(np.asarray(scan.image, dtype=np.float32), grid)
    found = confirm.find_needle(volume, np.asarray(toward_lps, dtype=float))
    return np.asarray(found.tip_lps_mm, dtype=float)
