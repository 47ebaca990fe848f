"""Controllers by name: the built-ins and plug-ins from the ``needlebot.controllers`` entry-point
group.

A factory is ``factory(context: ControlContext, **settings) -> Controller``. A user's package adds
one without touching needlebot, in its ``pyproject.toml``::

    [project.entry-points."needlebot.controllers"]
    my-ctrl = "my_pkg.my_module:make_controller"

or at run time with :func:`register`. Built-ins: ``mpc`` (offset-free, delay-aware; the best),
``mpc-delay-aware`` (the same), ``mpc-paper`` (the paper's formulation, no delay compensation, no
disturbance model), ``pid`` (the preset tuned for this plant), ``pid-paper`` (Kp=13, Ki=2, Kd=0).
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import logging
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from needlebot.controllers.base import ControlContext, Controller

log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "needlebot.controllers"

Factory = Callable[..., Controller]
T = TypeVar("T")

_REGISTRY: dict[str, Factory] = {}


class UnknownControllerError(ValueError):
    """No controller of that name; the message lists the available ones."""


class ControllerSettingsError(ValueError):
    """A setting that the controller does not have, or a bad value."""


def register(name: str, factory: Factory, *, replace: bool = False) -> None:
    """Make ``factory`` available as ``name``; an existing name needs ``replace=True``."""
    if not isinstance(name, str) or not name:
        raise ValueError("a controller name must be a non-empty string")
    if not callable(factory):
        raise ValueError(f"the factory for {name!r} is not callable")
    if name in _REGISTRY and not replace and _REGISTRY[name] is not factory:
        raise ValueError(f"a controller named {name!r} is already registered")
    _REGISTRY[name] = factory


def unregister(name: str) -> None:
    """Remove ``name`` registered with :func:`register` (no error when absent)."""
    _REGISTRY.pop(name, None)


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    return {ep.name: ep for ep in eps}


def available() -> list[str]:
    """Sorted names of the registered and entry-point controllers."""
    _ensure_builtins()
    return sorted(set(_REGISTRY) | set(_entry_points()))


def get_factory(name: str) -> Factory:
    """The factory registered (or advertised by an entry point) under ``name``."""
    _ensure_builtins()
    if name in _REGISTRY:
        return _REGISTRY[name]
    eps = _entry_points()
    if name in eps:
        try:
            factory = eps[name].load()
        except Exception as exc:  # noqa: BLE001 - report any import problem with its cause
            raise UnknownControllerError(
                f"controller plug-in {name!r} ({eps[name].value}) failed to load: {exc}"
            ) from exc
        if not callable(factory):
            raise UnknownControllerError(
                f"controller plug-in {name!r} ({eps[name].value}) is not callable"
            )
        return factory
    raise UnknownControllerError(
        f"unknown controller {name!r}; available: {', '.join(available())}"
    )


def create(name: str, context: ControlContext, **settings: Any) -> Controller:
    """Build the controller ``name`` for ``context`` with keyword ``settings``."""
    factory = get_factory(name)
    ctrl = factory(context, **settings)
    missing = [
        attr
        for attr in ("name", "preview_steps", "reset", "step", "stats")
        if not hasattr(ctrl, attr)
    ]
    if missing:
        raise ValueError(
            f"controller {name!r} lacks {', '.join(missing)} (see controllers.base.Controller)"
        )
    if int(ctrl.preview_steps) < 1:
        raise ValueError(f"controller {name!r} has preview_steps = {ctrl.preview_steps}, need >= 1")
    return ctrl


def settings_from_kwargs(cls: type[T], settings: Mapping[str, Any], controller: str = "") -> T:
    """Build the frozen settings dataclass ``cls`` from ``settings``; an unknown key is an error
    naming it (and the valid ones). Lists are turned into tuples (TOML arrays)."""
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(settings) - fields)
    who = f"controller {controller!r}" if controller else cls.__name__
    if unknown:
        raise ControllerSettingsError(
            f"unknown setting(s) {', '.join(unknown)} for {who}; valid: {', '.join(sorted(fields))}"
        )
    clean = {k: tuple(v) if isinstance(v, list) else v for k, v in settings.items()}
    try:
        return cls(**clean)
    except (TypeError, ValueError) as exc:
        raise ControllerSettingsError(f"bad settings for {who}: {exc}") from exc


# ---------------------------------------------------------------------------------- built-ins
_BUILTINS_DONE = False


def _ensure_builtins() -> None:
    global _BUILTINS_DONE
    if _BUILTINS_DONE:
        return
    _BUILTINS_DONE = True
    from needlebot.controllers import mpc, open_loop, pid

    def mpc_best(context: ControlContext, **settings: Any) -> Controller:
        return mpc.make_mpc(context, name="mpc", **settings)

    def mpc_delay_aware(context: ControlContext, **settings: Any) -> Controller:
        return mpc.make_mpc(context, name="mpc-delay-aware", **settings)

    def mpc_paper(context: ControlContext, **settings: Any) -> Controller:
        return mpc.make_mpc(context, name="mpc-paper", **{**mpc.PAPER_MPC_SETTINGS, **settings})

    def pid_tuned(context: ControlContext, **settings: Any) -> Controller:
        return pid.make_pid(context, name="pid", **settings)

    def pid_paper(context: ControlContext, **settings: Any) -> Controller:
        return pid.make_pid(context, name="pid-paper", **{**pid.PAPER_PID_GAINS, **settings})

    for name, factory in (
        ("mpc", mpc_best),
        ("mpc-delay-aware", mpc_delay_aware),
        ("mpc-paper", mpc_paper),
        ("pid", pid_tuned),
        ("pid-tuned", pid_tuned),
        ("pid-paper", pid_paper),
        ("open-loop", open_loop.make_open_loop),
    ):
        _REGISTRY.setdefault(name, factory)
