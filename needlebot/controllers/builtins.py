"""Registers the built-in controllers with their declared capabilities (imported once by the
``needlebot.controllers`` package, so the registry itself imports no controller)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from needlebot.controllers import mpc, open_loop, pid
from needlebot.controllers.base import ControlContext, Controller
from needlebot.controllers.registry import SearchParam, register

#: PID tuning's default space (an experiment's ``tune = true``, ``needlebot tune``): proportional
#: and integral gains on a log scale, wide enough around the preset not to clip a study.
PID_SEARCH_SPACE: dict[str, SearchParam] = {
    "kp": SearchParam(low=0.01, high=10.0, log=True),
    "ki": SearchParam(low=0.1, high=200.0, log=True),
}


#: The names :func:`register_builtins` registers (``registry.available()`` adds the plug-ins).
BUILTIN_NAMES = (
    "mpc",
    "mpc-delay-aware",
    "mpc-paper",
    "pid",
    "pid-tuned",
    "pid-paper",
    "open-loop",
)


def _preset(make: Callable[..., Controller], name: str, preset: dict[str, object]) -> Any:
    """A factory building ``make(context, name=name, **preset, **settings)``."""

    def factory(context: ControlContext, **settings: Any) -> Controller:
        return make(context, name=name, **{**preset, **settings})

    factory.__name__ = f"make_{name.replace('-', '_')}"
    factory.preset = dict(preset)  # type: ignore[attr-defined]  # read by a case's resume key
    return factory


def register_builtins() -> None:
    """Register mpc, mpc-delay-aware, mpc-paper, pid, pid-tuned, pid-paper and open-loop
    (``replace=True``: calling it again is harmless)."""
    mpc_presets: tuple[tuple[str, dict[str, object], str | None], ...] = (
        ("mpc", {}, None),
        ("mpc-delay-aware", {"delay_compensation": "known"}, None),
        ("mpc-paper", mpc.PAPER_MPC_SETTINGS, "MPC"),
    )
    for name, preset, row in mpc_presets:
        register(
            name,
            _preset(mpc.make_mpc, name, preset),
            needs_model=True,
            settings_type=mpc.MPCSettings,
            paper_row=row,
            replace=True,
        )
    for name, preset, row in (
        ("pid", {}, None),
        ("pid-tuned", {}, None),
        ("pid-paper", pid.PAPER_PID_GAINS, "pid"),
    ):
        register(
            name,
            _preset(pid.make_pid, name, preset),
            settings_type=pid.PIDSettings,
            search_space=PID_SEARCH_SPACE,
            paper_row=row,
            replace=True,
        )
    register(
        "open-loop",
        open_loop.make_open_loop,
        settings_type=open_loop.OpenLoopSettings,
        paper_row="reality",
        replace=True,
    )


register_builtins()
