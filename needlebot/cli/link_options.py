"""The link options shared by ``reach``, ``controller`` and ``ct target``: a preset with its
command direction changed, and the link's figures for the report."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

from needlebot.cli.numbers import number as _number
from needlebot.core.errors import UserError

if TYPE_CHECKING:
    from needlebot.link import LinkParams


def reach_link(
    name: str | None, delay_ms: str | None, jitter_ms: str | None, loss: str | None
) -> LinkParams:
    """The link of a reach: the preset ``name`` (default: ``constant``) with its command
    direction's delay (ms), uniform jitter (+- ms) and loss probability replaced where given."""
    from needlebot.link import ChannelParams, preset

    base = preset(name) if name is not None else preset("constant")
    changes: dict[str, object] = {}
    if delay_ms is not None:
        changes["delay_ms"] = _number(delay_ms, "--delay-ms")
    if jitter_ms is not None:
        jitter = _number(jitter_ms, "--jitter-ms")
        changes["jitter_ms"] = jitter
        changes["jitter"] = "uniform" if jitter > 0 else "none"
    if loss is not None:
        changes["loss"] = _number(loss, "--loss")
    try:
        up: ChannelParams = dataclasses.replace(base.uplink, **changes)  # type: ignore[arg-type]
    except UserError as exc:
        flag = {"delay_ms": "--delay-ms", "jitter_ms": "--jitter-ms", "loss": "--loss"}
        text = str(exc)
        for key, name_ in flag.items():
            text = text.replace(f"link.{key}", name_)
        raise UserError(text) from None
    return dataclasses.replace(base, uplink=up)


def link_figures(name: str | None, link: LinkParams, stats: dict[str, float]) -> dict:
    """The link of the run and what happened on it (packets sent and lost)."""
    up = link.uplink
    return {
        "preset": name or "constant",
        "delay_ms": up.delay_ms,
        "jitter": up.jitter,
        "jitter_ms": up.jitter_ms,
        "loss": up.loss,
        **{k[len("link_") :]: v for k, v in stats.items() if k.startswith("link_")},
    }
