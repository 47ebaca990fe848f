"""The robot workphases of the BRP protocol (SlicerOpenIGTLink's prostate robots), as a state
machine that turns each incoming message into the replies (pyigtl messages) and drives the robot.

- STRING ``CMD_<id>`` carries a phase name. Accepted: STRING ``ACK_<id>`` (the phase name) and
  STATUS ``CURRENT_STATUS`` (OK, error name = the phase). Refused: one STATUS named after the
  requested phase, error name = the phase the robot stays in, the reason as its message:
  ``ACCESS_DENIED`` for TARGETING before a calibration (or MOVE_TO_TARGET without a target),
  ``ILLEGAL_INSTRUCTION`` for a transition the table below forbids or an unknown phase.
- TRANSFORM ``CLB_<id>`` in CALIBRATION: the robot-to-RAS matrix (mm). Rigid: TRANSFORM
  ``ACK_<id>`` (the matrix) and STATUS ``CALIBRATION`` OK; else STATUS ``CALIBRATION``
  ``CONFIG_ERROR`` with the reason.
- TRANSFORM ``TGT_<id>`` (its translation the target, RAS mm) or a POINT in TARGETING: refused
  when unreachable (STATUS ``TARGET`` ``CONFIG_ERROR``, the kinematics' reason); else TRANSFORM
  ``ACK_<id>`` (TGT only), STATUS ``TARGET`` OK and TRANSFORM ``REACHABLE_TARGET`` (the needle
  pose that reaches it).
- MOVE_TO_TARGET moves; :meth:`Workphases.poll` (20 Hz) gives TRANSFORM ``CURRENT_POSITION``
  while the robot moves and STRINGs ``IS_IN_TARGETING_POS`` / ``HAS_REACHED_TARGET`` ("TRUE")
  once each. STOP decelerates, EMERGENCY freezes the motors at once (left only by START_UP).
"""

from __future__ import annotations

import logging
from enum import StrEnum
from typing import TYPE_CHECKING, Protocol

import numpy as np
from pyigtl import MessageBase, StringMessage, TransformMessage

from needlebot.igtl import frames
from needlebot.igtl.status import StatusCode, StatusMessage
from needlebot.kinematics import Geometry, UnreachableError

if TYPE_CHECKING:  # pragma: no cover
    from needlebot.igtl.robot import RobotSample

log = logging.getLogger(__name__)


class Phase(StrEnum):
    START_UP = "START_UP"
    PLANNING = "PLANNING"
    CALIBRATION = "CALIBRATION"
    TARGETING = "TARGETING"
    MOVE_TO_TARGET = "MOVE_TO_TARGET"
    MANUAL = "MANUAL"
    STOP = "STOP"
    EMERGENCY = "EMERGENCY"


P = Phase
#: START_UP (a restart: a new session begins with it), STOP and EMERGENCY go from every phase;
#: EMERGENCY is left only by START_UP.
_ANYTIME = frozenset({P.START_UP, P.STOP, P.EMERGENCY})
#: Phase -> the phases a CMD may go to from it. None is the robot before its first command.
ALLOWED: dict[Phase | None, frozenset[Phase]] = {
    None: _ANYTIME,
    P.START_UP: frozenset({P.PLANNING, P.CALIBRATION, P.TARGETING}) | _ANYTIME,
    P.PLANNING: frozenset({P.PLANNING, P.CALIBRATION, P.TARGETING}) | _ANYTIME,
    P.CALIBRATION: frozenset({P.PLANNING, P.CALIBRATION, P.TARGETING}) | _ANYTIME,
    P.TARGETING: frozenset({P.PLANNING, P.CALIBRATION, P.TARGETING, P.MOVE_TO_TARGET, P.MANUAL})
    | _ANYTIME,
    P.MOVE_TO_TARGET: frozenset({P.PLANNING, P.TARGETING, P.MANUAL}) | _ANYTIME,
    P.MANUAL: frozenset({P.PLANNING, P.TARGETING}) | _ANYTIME,
    P.STOP: frozenset({P.PLANNING, P.TARGETING, P.MANUAL}) | _ANYTIME,
    P.EMERGENCY: frozenset({P.START_UP, P.EMERGENCY}),
}


class RobotPort(Protocol):
    """What the workphases need of the robot (:class:`~needlebot.igtl.robot.RealTimeRobot`)."""

    geometry: Geometry
    in_position: bool
    reached: bool
    failure: str | None

    def move_to(self, q_m: np.ndarray, tip_target_m: np.ndarray) -> float: ...
    def stop(self) -> None: ...
    def emergency(self) -> None: ...
    def release(self) -> None: ...
    def moving(self) -> bool: ...
    def latest(self) -> RobotSample: ...


def _status(device: str, code: StatusCode, error_name: str = "", text: str = "") -> StatusMessage:
    return StatusMessage(code, 0, error_name[:20], text, device_name=device)


class Workphases:
    """The protocol state: the phase, the calibration (robot-to-RAS, mm) and the target."""

    def __init__(self, robot: RobotPort) -> None:
        self.robot = robot
        self.geometry = robot.geometry
        self.phase: Phase | None = None
        self.calibration: np.ndarray | None = None
        self.target_q_m: np.ndarray | None = None
        self.target_tip_m: np.ndarray | None = None
        self._announced: set[str] = set()
        #: set when HAS_REACHED_TARGET goes out: the server may send a confirmation scan
        self.confirmation_due = False

    # ------------------------------------------------------------------ incoming
    def handle(self, message: MessageBase) -> list[MessageBase]:
        """The replies to one message from the navigation software."""
        name, kind = message.device_name, message.message_type
        if kind == "STRING" and name.startswith("CMD_"):
            return self._command(name[4:], message.string.strip())
        if kind == "TRANSFORM" and name.startswith("CLB_"):
            return self._calibrate(name[4:], np.asarray(message.matrix, dtype=float))
        if kind == "TRANSFORM" and name.startswith("TGT_"):
            return self._target(name[4:], np.asarray(message.matrix, dtype=float)[:3, 3])
        if kind == "POINT" and message.positions is not None and len(message.positions):
            return self._target(None, np.asarray(message.positions, dtype=float).reshape(-1, 3)[0])
        if kind == "STATUS":
            return []  # the navigation software's own status: nothing to answer
        text = f"{kind} {name!r} is not a message of this robot's protocol"
        log.warning("refused: %s", text)
        return [_status(name or kind, StatusCode.ILLEGAL_INSTRUCTION, self._phase_name(), text)]

    def _phase_name(self) -> str:
        return self.phase.value if self.phase is not None else "UNDEFINED"

    def _command(self, query_id: str, text: str) -> list[MessageBase]:
        try:
            wanted = Phase(text)
        except ValueError:
            known = ", ".join(p.value for p in Phase)
            return [
                _status(
                    "CURRENT_STATUS",
                    StatusCode.ILLEGAL_INSTRUCTION,
                    self._phase_name(),
                    f"unknown workphase {text!r} (known: {known})",
                )
            ]
        refusal = self._refusal(wanted)
        if refusal is not None:
            code, why = refusal
            log.info("CMD_%s %s refused: %s", query_id, wanted.value, why)
            return [_status(wanted.value, code, self._phase_name(), why)]
        self._enter(wanted)
        return [
            StringMessage(wanted.value, device_name=f"ACK_{query_id}"),
            _status("CURRENT_STATUS", StatusCode.OK, wanted.value, f"entered {wanted.value}"),
        ]

    def _refusal(self, wanted: Phase) -> tuple[StatusCode, str] | None:
        if self.robot.failure is not None:
            return StatusCode.HARDWARE_FAILURE, f"the robot's loop failed: {self.robot.failure}"
        if wanted not in ALLOWED[self.phase]:
            allowed = ", ".join(sorted(p.value for p in ALLOWED[self.phase]))
            return (
                StatusCode.ILLEGAL_INSTRUCTION,
                f"{wanted.value} is not allowed from {self._phase_name()} (allowed: {allowed})",
            )
        if wanted is P.TARGETING and self.calibration is None:
            return StatusCode.ACCESS_DENIED, "TARGETING needs a calibration (CLB_ TRANSFORM) first"
        if wanted is P.MOVE_TO_TARGET and self.target_q_m is None:
            return StatusCode.ACCESS_DENIED, "MOVE_TO_TARGET needs a reachable target first"
        return None

    def _enter(self, wanted: Phase) -> None:
        previous, self.phase = self.phase, wanted
        log.info("workphase %s -> %s", previous.value if previous else "UNDEFINED", wanted.value)
        leaving_move = previous is P.MOVE_TO_TARGET and wanted is not P.MOVE_TO_TARGET
        if leaving_move and wanted is not P.EMERGENCY and self.robot.moving():
            self.robot.stop()  # leaving the move mid-way: brake, do not jump
        if wanted is P.EMERGENCY:
            self.robot.emergency()
        elif wanted is P.STOP:
            self.robot.stop()
        elif wanted is P.START_UP:
            self.robot.release()
            self.target_q_m = self.target_tip_m = None
        elif wanted is P.MOVE_TO_TARGET:
            assert self.target_q_m is not None and self.target_tip_m is not None
            self._announced -= {"final", "IS_IN_TARGETING_POS", "HAS_REACHED_TARGET"}
            duration = self.robot.move_to(self.target_q_m, self.target_tip_m)
            log.info("moving to the target: %.2f s", duration)

    def _calibrate(self, query_id: str, matrix: np.ndarray) -> list[MessageBase]:
        if self.phase is not P.CALIBRATION:
            why = f"a calibration is taken in CALIBRATION, the robot is in {self._phase_name()}"
            return [_status("CALIBRATION", StatusCode.ACCESS_DENIED, self._phase_name(), why)]
        problem = frames.rigid_problem(matrix)
        if problem is not None:
            why = f"CLB_{query_id} is not a rigid robot-to-RAS transform: {problem}"
            log.info("calibration refused: %s", why)
            return [_status("CALIBRATION", StatusCode.CONFIG_ERROR, "CALIBRATION", why)]
        self.calibration = matrix.copy()
        self.target_q_m = self.target_tip_m = None  # a target of the old calibration is void
        return [
            TransformMessage(matrix, device_name=f"ACK_{query_id}"),
            _status("CALIBRATION", StatusCode.OK, "CALIBRATION", "calibration accepted"),
        ]

    def _target(self, query_id: str | None, target_ras_mm: np.ndarray) -> list[MessageBase]:
        if self.phase is not P.TARGETING or self.calibration is None:
            why = f"a target is taken in TARGETING, the robot is in {self._phase_name()}"
            return [_status("TARGET", StatusCode.ACCESS_DENIED, self._phase_name(), why)]
        robot_mm = frames.apply(np.linalg.inv(self.calibration), target_ras_mm)
        tip_m = robot_mm * 1e-3
        try:
            q = self.geometry.inverse(tip_m)
        except UnreachableError as exc:
            log.info("target refused: %s", exc)
            return [_status("TARGET", StatusCode.CONFIG_ERROR, "TARGET", str(exc))]
        self.target_q_m, self.target_tip_m = q, tip_m
        pose = frames.needle_pose(self.calibration, tip_m, self.geometry.direction(q))
        out: list[MessageBase] = []
        if query_id is not None:
            out.append(TransformMessage(self._echo(target_ras_mm), device_name=f"ACK_{query_id}"))
        out.append(_status("TARGET", StatusCode.OK, "TARGET", "target reachable"))
        out.append(TransformMessage(pose, device_name="REACHABLE_TARGET"))
        return out

    @staticmethod
    def _echo(target_ras_mm: np.ndarray) -> np.ndarray:
        m = np.eye(4)
        m[:3, 3] = target_ras_mm
        return m

    # ------------------------------------------------------------------ outgoing, periodic
    def poll(self) -> list[MessageBase]:
        """What the robot streams now (called at the stream rate): CURRENT_POSITION while it
        moves under MOVE_TO_TARGET or STOP, and the in-position strings once each."""
        if self.robot.failure is not None and "failure" not in self._announced:
            self._announced.add("failure")  # once: the loop stopped, the motors hold
            self.phase = P.EMERGENCY
            why = f"the robot's loop failed and its motors hold: {self.robot.failure}"
            return [_status("CURRENT_STATUS", StatusCode.HARDWARE_FAILURE, "EMERGENCY", why)]
        if self.calibration is None or self.phase not in (P.MOVE_TO_TARGET, P.STOP):
            return []
        out: list[MessageBase] = []
        moving = self.robot.moving() or (self.phase is P.MOVE_TO_TARGET and not self.robot.reached)
        if moving or "final" not in self._announced:
            out.append(self.position())
            if not moving:
                self._announced.add("final")
        if self.phase is P.MOVE_TO_TARGET:
            for flag, device in (
                (self.robot.in_position, "IS_IN_TARGETING_POS"),
                (self.robot.reached, "HAS_REACHED_TARGET"),
            ):
                if flag and device not in self._announced:
                    self._announced.add(device)
                    out.append(StringMessage("TRUE", device_name=device))
                    self.confirmation_due = device == "HAS_REACHED_TARGET"
        return out

    def position(self) -> TransformMessage:
        """TRANSFORM CURRENT_POSITION: the needle pose in RAS (mm), stamped when sampled."""
        assert self.calibration is not None
        s = self.robot.latest()
        pose = frames.needle_pose(self.calibration, s.tip_m, s.direction)
        return TransformMessage(pose, timestamp=s.wall_s, device_name="CURRENT_POSITION")

    def client_lost(self) -> None:
        """The navigation software went away: a move under way is braked to rest (STOP)."""
        if self.phase is P.MOVE_TO_TARGET and (self.robot.moving() or not self.robot.reached):
            log.warning("client lost mid-move: the robot brakes to rest and holds (STOP)")
            self.phase = P.STOP
            self.robot.stop()
