"""Both directions of the remote link: commands out (uplink), encoder readings back (downlink)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from needlebot.link.channel import Channel, ChannelParams
from needlebot.link.packets import CommandPacket, MeasurementPacket, new_tuple


@dataclass(frozen=True)
class LinkParams:
    """A link: one :class:`ChannelParams` per direction.

    Attributes:
        uplink: controller -> robot (command packets).
        downlink: robot -> controller (measurement packets).
    """

    uplink: ChannelParams = field(default_factory=ChannelParams)
    downlink: ChannelParams = field(default_factory=ChannelParams)


class Link:
    """The link of one run; every random draw from generators seeded by ``seed``.

    Args:
        params: both directions.
        seed: seed of the link's generators (the two directions draw independently).
    """

    def __init__(self, params: LinkParams | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else LinkParams()
        up, down = np.random.SeedSequence(seed).spawn(2)
        self.uplink = Channel(self.params.uplink, up)
        self.downlink = Channel(self.params.downlink, down)

    def send_command(
        self,
        t_s: float,
        seq: int,
        plan_rad: np.ndarray,
        period_s: float,
        apply_s: float | None = None,
    ) -> float | None:
        """Send a command plan (k, 4) (rad, rows ``period_s`` apart) at ``t_s`` (s), optionally
        planned to start at ``apply_s`` (s). Returns its arrival time (s), or None if lost."""
        # made every control period: the tuple directly, not through the generated __new__
        packet = new_tuple(CommandPacket, (seq, t_s, plan_rad, period_s, apply_s))
        return self.uplink.send(t_s, packet)

    def commands_due(self, t_s: float) -> list[tuple[float, CommandPacket]]:
        """Command packets arrived at the robot by ``t_s`` (s): (arrival_s, packet), in arrival
        order."""
        return self.uplink.due(t_s)

    def next_command_arrival_s(self) -> float | None:
        """When the next command packet in flight arrives (s), or None."""
        return self.uplink.next_arrival_s()

    def send_measurement(self, packet: MeasurementPacket) -> float | None:
        """Send a measurement packet at its ``sent_s``; its arrival time (s), or None if lost."""
        return self.downlink.send(packet.sent_s, packet)

    def measurements_due(self, t_s: float) -> list[tuple[float, MeasurementPacket]]:
        """Measurement packets arrived at the controller by ``t_s`` (s): (arrival_s, packet),
        in arrival order."""
        return self.downlink.due(t_s)
