"""The remote link between controller and robot: packets, channels, the robot's playout buffer
and the controller's delay estimator (see ``docs/link.md``)."""

from needlebot.link.channel import Channel, ChannelParams
from needlebot.link.estimator import DelayEstimator
from needlebot.link.link import Link, LinkParams
from needlebot.link.packets import CommandPacket, LinkEcho, MeasurementPacket
from needlebot.link.playout import Playout, PlayoutParams
from needlebot.link.presets import PRESETS, preset

__all__ = [
    "PRESETS",
    "Channel",
    "ChannelParams",
    "CommandPacket",
    "DelayEstimator",
    "Link",
    "LinkEcho",
    "LinkParams",
    "MeasurementPacket",
    "Playout",
    "PlayoutParams",
    "preset",
]
