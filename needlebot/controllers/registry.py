"""Controllers by name: the built-ins and plug-ins from the ``needlebot.controllers`` entry-point
group.

A factory is ``factory(context: ControlContext, **settings) -> Controller``. A user's package adds
one without touching needlebot, in its ``pyproject.toml``::

    [project.entry-points."needlebot.controllers"]
    my-ctrl = "my_pkg.my_module:make_controller"

or at run time with :func:`register`. The built-ins are registered by
:mod:`needlebot.controllers.builtins` when the package is imported: ``mpc`` (offset-free,
delay-aware; the best), ``mpc-delay-aware`` (the same), ``mpc-paper`` (the paper's formulation,
no delay compensation, no disturbance model), ``pid`` (the preset tuned for this plant),
``pid-paper`` (the paper's gains) and ``open-loop``.
"""

from __future__ import annotations

import difflib
import importlib.metadata
import inspect
import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from needlebot.controllers.base import ControlContext, Controller
from needlebot.core.config import ConfigError, build, key_path
from needlebot.core.errors import NeedlebotError, UserError
from needlebot.core.tomllines import lookup_line

log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "needlebot.controllers"

Factory = Callable[..., Controller]


@dataclass(frozen=True)
class SearchParam:
    """One tunable setting's search range.

    Either a numeric range ``low``..``high`` (``log``: sampled on a log scale; ``integer``: whole
    numbers) or a list of ``choices``.
    """

    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False
    choices: tuple[Any, ...] = ()

    def __post_init__(self) -> None:
        if self.choices:
            if self.low is not None or self.high is not None:
                raise UserError("a search parameter has either choices or low/high, not both")
            return
        if self.low is None or self.high is None:
            raise UserError("a search parameter needs low and high (or choices)")
        if not self.low < self.high:
            raise UserError(f"search range low = {self.low} must be below high = {self.high}")
        if self.log and self.low <= 0:
            raise UserError(f"a log-scale search range needs low > 0, got {self.low}")


@dataclass(frozen=True)
class ControllerInfo:
    """What a registered controller is and needs, declared where it is registered.

    Attributes:
        name: the registry name.
        factory: ``factory(context, **settings) -> Controller``.
        needs_model: build its context with the identified plant model (runs identification).
        settings_type: the frozen dataclass of the factory's keyword settings, or None when the
            factory takes free-form settings; used to validate settings before any run.
        search_space: the default tuning space, setting name -> range (empty: not tunable by
            default).
        paper_row: the family of the paper's Table 1 rows this controller reproduces
            (``"MPC"``, ``"pid"``, ``"reality"``), or None.
    """

    name: str
    factory: Factory
    needs_model: bool = False
    settings_type: type | None = None
    search_space: Mapping[str, SearchParam] = field(default_factory=dict)
    paper_row: str | None = None


_REGISTRY: dict[str, ControllerInfo] = {}


class UnknownControllerError(UserError):
    """No controller of that name; the message lists the available ones."""


def register(
    name: str,
    factory: Factory,
    *,
    needs_model: bool = False,
    settings_type: type | None = None,
    search_space: Mapping[str, SearchParam] | None = None,
    paper_row: str | None = None,
    replace: bool = False,
) -> ControllerInfo:
    """Make ``factory`` available as ``name`` with its declared capabilities (see
    :class:`ControllerInfo`); an existing name needs ``replace=True``."""
    if not isinstance(name, str) or not name:
        raise UserError("a controller name must be a non-empty string")
    if not callable(factory):
        raise UserError(f"the factory for {name!r} is not callable")
    if name in _REGISTRY and not replace and _REGISTRY[name].factory is not factory:
        raise UserError(f"a controller named {name!r} is already registered")
    entry = ControllerInfo(
        name=name,
        factory=factory,
        needs_model=needs_model,
        settings_type=settings_type,
        search_space=dict(search_space or {}),
        paper_row=paper_row,
    )
    _REGISTRY[name] = entry
    return entry


def unregister(name: str) -> None:
    """Remove ``name`` registered with :func:`register` (no error when absent)."""
    _REGISTRY.pop(name, None)


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    return {ep.name: ep for ep in eps}


def available() -> list[str]:
    """Sorted names of the registered and entry-point controllers."""
    return sorted(set(_REGISTRY) | set(_entry_points()))


def info(name: str) -> ControllerInfo:
    """The registration of ``name``: a built-in, one made with :func:`register`, or an entry
    point. An entry point may name a factory (no declared capabilities) or a
    :class:`ControllerInfo`."""
    if name in _REGISTRY:
        return _REGISTRY[name]
    eps = _entry_points()
    if name in eps:
        try:
            obj = eps[name].load()
        except Exception as exc:  # noqa: BLE001 - report any import problem with its cause
            raise UnknownControllerError(
                f"controller plug-in {name!r} ({eps[name].value}) failed to load: {exc}"
            ) from exc
        if isinstance(obj, ControllerInfo):
            return obj
        if not callable(obj):
            raise UnknownControllerError(
                f"controller plug-in {name!r} ({eps[name].value}) is not callable"
            )
        return ControllerInfo(name=name, factory=obj)
    raise UnknownControllerError(
        f"unknown controller {name!r}; available: {', '.join(available())}"
    )


def _keyword_names(factory: Factory) -> list[str] | None:
    """The settings ``factory(context, **settings)`` names in its signature, or None when it
    takes any (``**settings``) or has no signature to read."""
    try:
        params = list(inspect.signature(factory).parameters.values())[1:]
    except (TypeError, ValueError):
        return None
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return None
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return [p.name for p in params if p.kind in kinds]


def check_settings(
    name: str,
    settings: Mapping[str, Any],
    *,
    source: str = "<dict>",
    lines: Mapping[str, int] | None = None,
    prefix: str = "settings",
) -> None:
    """Check ``settings`` for the controller ``name`` before any run, a plug-in's as a
    built-in's: by its declared ``settings_type`` (keys, types, ranges), else by the keywords
    its factory names (when it names them).

    Raises:
        UnknownControllerError: no controller ``name``.
        ConfigError: an unknown (misspelt) or bad setting, naming it (and its line).
    """
    entry = info(name)
    if entry.settings_type is not None:
        build(entry.settings_type, settings, source=source, lines=lines, prefix=prefix)
        return
    names = _keyword_names(entry.factory)
    if names is None:
        return
    for key in settings:
        if key not in names:
            path = key_path(prefix, str(key))
            close = difflib.get_close_matches(str(key), names, n=1, cutoff=0.6)
            hint = f"did you mean '{close[0]}'?" if close else f"valid keys: {', '.join(names)}"
            line = lookup_line(lines, path)
            raise ConfigError(source, path, line, f"unknown key '{path}' ({hint})")


def get_factory(name: str) -> Factory:
    """The factory registered (or advertised by an entry point) under ``name``."""
    return info(name).factory


def create(name: str, context: ControlContext, **settings: Any) -> Controller:
    """Build the controller ``name`` for ``context`` with keyword ``settings``."""
    factory = get_factory(name)
    try:
        ctrl = factory(context, **settings)
    except NeedlebotError:
        raise
    except (TypeError, ValueError) as exc:
        # a plug-in refusing its settings (an unexpected keyword, a bad value): one line
        if not settings or (isinstance(exc, TypeError) and "argument" not in str(exc)):
            raise
        raise UserError(f"controller {name!r} refused its settings: {exc}") from exc
    missing = [
        attr
        for attr in ("name", "preview_steps", "reset", "step", "stats")
        if not hasattr(ctrl, attr)
    ]
    if missing:
        raise UserError(
            f"controller {name!r} lacks {', '.join(missing)} (see controllers.base.Controller)"
        )
    if int(ctrl.preview_steps) < 1:
        raise UserError(f"controller {name!r} has preview_steps = {ctrl.preview_steps}, need >= 1")
    return ctrl
