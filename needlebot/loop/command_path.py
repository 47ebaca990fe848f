"""The command path of one closed-loop run: the link it goes through (``LoopParams.link``, or
the constant delays of a run without one) and the session that carries it, a
:class:`~needlebot.link.session.LinkSession` over a link, a
:class:`~needlebot.link.constant.ConstantSession` (the same results, without the link's
packets and heap) without one."""

from __future__ import annotations

import numpy as np

from needlebot.link import ChannelParams, LinkParams, PlayoutParams
from needlebot.link.clocks import SimClock
from needlebot.link.constant import ConstantSession
from needlebot.link.session import LinkSession
from needlebot.loop.params import LoopParams

#: What carries a run's commands out and its measurements back.
Session = LinkSession | ConstantSession


def effective_link(params: LoopParams) -> tuple[LinkParams, PlayoutParams]:
    """The link a run goes through and the robot's playout: ``params.link`` with its playout,
    or, without one, the constant command delay and the measurement delay (+ uniform jitter on
    ``0..measurement_jitter_ms``) on the way back, applied on arrival."""
    if params.link is not None:
        return params.link, params.playout
    jitter = params.measurement_jitter_ms / 2.0
    down = ChannelParams(
        delay_ms=params.measurement_delay_ms + jitter,
        jitter="uniform" if jitter > 0 else "none",
        jitter_ms=jitter,
    )
    link = LinkParams(uplink=ChannelParams(delay_ms=params.command_delay_ms), downlink=down)
    return link, PlayoutParams(mode="arrival")


def open_session(params: LoopParams, dt_s: float, t0_s: float, u0_rad: np.ndarray) -> Session:
    """The session of a run at physics step ``dt_s`` (s) whose step 0 is at ``t0_s`` (s),
    holding ``u0_rad`` (4,) rad until the first command arrives."""
    link, playout = effective_link(params)
    clock = robot_clock(params)
    if params.link is None:
        return ConstantSession(link, params.seed, dt_s, t0_s, u0_rad, clock=clock)
    return LinkSession(link, playout, params.seed, dt_s, t0_s, u0_rad, clock=clock)


def robot_clock(params: LoopParams) -> SimClock | None:
    """The robot's own clock of a run, None when the two ends share one."""
    if not (params.clock_offset_ms or params.clock_drift_ppm):
        return None
    return SimClock(params.clock_offset_ms, params.clock_drift_ppm, params.clock_asymmetry_ms)
