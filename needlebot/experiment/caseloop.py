"""The loop parameters of one case (its delay or link, its seed, lead-in, live reference) and the
experiment-level checks of ``[loop]``."""

from __future__ import annotations

import dataclasses
from typing import Any

from needlebot.core.errors import UserError
from needlebot.link import LinkParams
from needlebot.loop import LoopParams

#: ``[loop]`` keys an experiment does not take: the delay and the link come from the case
#: (``delays_ms``, ``[[scenarios]]``), the seed from the experiment's ``seeds``, the live
#: reference from the controller.
PER_CASE_LOOP_KEYS = ("command_delay_ms", "seed", "link", "live_reference")
#: Of those, the ones a programmatic configuration may not set either (``needlebot reach`` puts
#: its link in ``LoopParams.link``: every case runs over it unless a scenario gives its own).
CASE_ONLY_LOOP_KEYS = ("command_delay_ms", "seed")


def check_loop(loop: LoopParams) -> None:
    """The experiment-level check of ``[loop]``: no per-case key set (the ranges of its
    settings are :class:`LoopParams`' own)."""
    for key in CASE_ONLY_LOOP_KEYS:
        if getattr(loop, key, None):
            raise UserError(
                f"loop.{key} is not an experiment setting: the delay and the link come from "
                "delays_ms and [[scenarios]], the seed from seeds, the live reference from "
                "the controller"
            )


def case_loop(
    loop: LoopParams,
    delay_ms: float,
    seed: int,
    lead_in_s: float = -1.0,
    link: LinkParams | None = None,
    live_reference: bool = False,
) -> LoopParams:
    """The :class:`LoopParams` of one case: its constant delay or its link (a scenario's, else
    the loop's own; then no constant delay), its seed, the controller's lead-in when it has one
    (``lead_in_s >= 0``) and the live reference."""
    over_link = link is not None or loop.link is not None
    changes: dict[str, Any] = {"command_delay_ms": 0.0 if over_link else delay_ms, "seed": seed}
    if lead_in_s >= 0:
        changes["lead_in_s"] = lead_in_s
    if link is not None:
        changes["link"] = link
    if live_reference:
        changes["live_reference"] = True
    try:
        return dataclasses.replace(loop, **changes)
    except ValueError as exc:
        raise UserError(f"loop: {exc}") from None
