"""Named link presets (sources in ``docs/link.md``). Delays are one-way, in ms.

The scenario presets ``jittery-250``, ``bursty-150`` and ``drift-100-300`` put their named delay
on the command direction, as the paper's transport delay TD, and a LAN on the way back, so that
they compare with Table 1's rows; ``lan`` and ``transatlantic`` are symmetric links.
"""

from __future__ import annotations

from collections.abc import Callable

from needlebot.core.errors import UserError
from needlebot.link.channel import ChannelParams
from needlebot.link.link import LinkParams

#: A switched LAN, one way: 0.5 ms, 0.1 ms normal jitter, no loss.
LAN = ChannelParams(delay_ms=0.5, jitter="normal", jitter_ms=0.1)


def constant(delay_ms: float = 0.0) -> LinkParams:
    """The paper's transport delay: ``delay_ms`` on the commands, nothing else."""
    return LinkParams(uplink=ChannelParams(delay_ms=delay_ms), downlink=ChannelParams())


def lan() -> LinkParams:
    """A LAN both ways."""
    return LinkParams(uplink=LAN, downlink=LAN)


def transatlantic() -> LinkParams:
    """Operation Lindbergh's 155 ms mean round trip: 72.5 ms minimum each way plus a gamma tail
    (std 3.5 ms, mean 5 ms), 0.1 % loss."""
    way = ChannelParams(delay_ms=72.5, jitter="gamma", jitter_ms=3.5, gamma_shape=2.0, loss=0.001)
    return LinkParams(uplink=way, downlink=way)


def jittery_250() -> LinkParams:
    """250 ms +- 50 ms (uniform) command delay with 1 % independent loss."""
    up = ChannelParams(delay_ms=250.0, jitter="uniform", jitter_ms=50.0, loss=0.01)
    return LinkParams(uplink=up, downlink=LAN)


def bursty_150() -> LinkParams:
    """150 ms command delay, 5 % loss in Gilbert-Elliott bursts of 4 packets on average."""
    up = ChannelParams(delay_ms=150.0, burst_loss=0.05, burst_length=4.0)
    return LinkParams(uplink=up, downlink=LAN)


def drift_100_300(duration_s: float = 10.0) -> LinkParams:
    """A command delay drifting linearly from 100 to 300 ms over ``duration_s`` (the run)."""
    up = ChannelParams(delay_ms=100.0, drift_to_ms=300.0, drift_duration_s=duration_s)
    return LinkParams(uplink=up, downlink=LAN)


PRESETS: dict[str, Callable[[], LinkParams]] = {
    "constant": constant,
    "lan": lan,
    "transatlantic": transatlantic,
    "jittery-250": jittery_250,
    "bursty-150": bursty_150,
    "drift-100-300": drift_100_300,
}


def preset(name: str) -> LinkParams:
    """The preset ``name`` with its default arguments (``constant``: 0 ms)."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise UserError(
            f"link preset {name!r} is unknown; choose one of {', '.join(PRESETS)}"
        ) from None
