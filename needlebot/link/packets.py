"""Timestamped, sequence-numbered packets of the link, one type per direction.

Times are seconds of the simulation clock, which both ends share (the robot and the controller
are assumed clock-synchronised, as a playout at "sender time + delay" needs anyway). Packets are
named tuples: immutable, and cheap to make several times per control period.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: Makes a named tuple of the tuple of all its fields, as its generated ``__new__`` does, without
#: that wrapper's cost (as much as the tuple's): for the packets made every control period.
new_tuple = tuple.__new__


def sum_sq4(v: np.ndarray) -> float:
    """|v|^2 of a (4,) array (a command, a reading) in plain floats: the cheap finiteness test
    of the values made every control period (a numpy call on four values costs more)."""
    a, b, c, d = v.tolist()
    return float(a * a + b * b + c * c + d * d)


class CommandPacket(NamedTuple):
    """Controller -> robot: a short plan of motor-angle commands.

    Attributes:
        seq: sequence number, increasing by one per packet sent (from 0).
        sent_s: sender's timestamp (s).
        plan_rad: (k, 4) motor-angle commands (rad); row j is meant for ``period_s * j`` after
            row 0, so that a lost packet is bridged by the rows of the one before.
        period_s: spacing of the plan's rows (s), the control period.
        apply_s: planned application time of row 0 (s, sender's clock), or ``None`` to let the
            robot's playout choose it (``sent_s`` + its playout delay).
    """

    seq: int
    sent_s: float
    plan_rad: np.ndarray
    period_s: float
    apply_s: float | None = None


class MeasurementPacket(NamedTuple):
    """Robot -> controller: encoder readings and echoes of the command side.

    Attributes:
        seq: sequence number of this measurement (from 0).
        sent_s: robot's timestamp of the reading (s).
        blocks_m: (4,) encoder readings (m).
        cmd_seq: sequence number of the command packet whose plan is in force (-1: none yet).
        cmd_row: row of that plan in force (-1: none yet).
        cmd_sent_s: sender timestamp of the packet in force (s; nan: none yet).
        cmd_applied_s: robot time at which that row took effect (s; nan: none yet).
        rx_seq: the command packet the robot received last, in arrival order (-1: none yet).
        rx_sent_s: its sender timestamp (s; nan: none).
        rx_received_s: robot time at which it arrived (s; nan: none).
    """

    seq: int
    sent_s: float
    blocks_m: np.ndarray
    cmd_seq: int = -1
    cmd_row: int = -1
    cmd_sent_s: float = float("nan")
    cmd_applied_s: float = float("nan")
    rx_seq: int = -1
    rx_sent_s: float = float("nan")
    rx_received_s: float = float("nan")


class LinkEcho(NamedTuple):
    """What the controller learns from the newest measurement packet: the robot's echoes of the
    command side and the packet's own times (s of the shared clock).

    Attributes:
        seq: sequence number of the measurement packet.
        sent_s: robot time of the reading.
        received_s: controller time at which the packet arrived.
        cmd_seq, cmd_row, cmd_sent_s, cmd_applied_s, rx_seq, rx_sent_s, rx_received_s: as in
            :class:`MeasurementPacket`.
    """

    seq: int
    sent_s: float
    received_s: float
    cmd_seq: int = -1
    cmd_row: int = -1
    cmd_sent_s: float = float("nan")
    cmd_applied_s: float = float("nan")
    rx_seq: int = -1
    rx_sent_s: float = float("nan")
    rx_received_s: float = float("nan")

    @classmethod
    def of(cls, packet: MeasurementPacket, received_s: float) -> LinkEcho:
        """The echo of ``packet`` received at ``received_s`` (s)."""
        # positionally: the fields after blocks_m are the echo's, in the same order
        return new_tuple(cls, (packet[0], packet[1], received_s) + packet[3:])
