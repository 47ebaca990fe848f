"""Per process, MPC cores built once for what determines them, handed out as fresh copies.

A sweep's worker runs case after case with the same identified model, settings and limits, and
every learned-delay case builds the same delay cores (a drifting link about twenty). What a core
computes at build time (prediction matrices, gains, QP Hessians and factors, the fast path's
blocks) depends only on its model, settings, context and delay, so it is built once per process
as a *template* that is never stepped. :func:`mpc_core` returns a copy of it that shares those
arrays, made read-only, and owns freshly allocated mutable state (the buffer ``w`` and its
views, the fast path's scratch, each QP group's bounds and back end, the counters): two live
controllers never share anything they write, and a copy starts exactly as a newly built core.
"""

from __future__ import annotations

import dataclasses
import threading
from typing import Any

import numpy as np

from needlebot.controllers.base import ControlContext
from needlebot.controllers.mpc.controller import MPC
from needlebot.controllers.mpc.settings import MPCSettings

#: Templates kept per process (a learned delay's controller uses one per delay it plans at, up
#: to ``max_delay_ms`` / Ts + 1); the oldest half is dropped beyond this, to bound the memory.
_MAX_TEMPLATES = 64
#: The attributes of a core that it writes after its build (allocated anew for every copy, or
#: plain values set again below); every other array is shared with the template, read-only.
_OWN = frozenset({"_w", "_z", "_xi", "_s", "_u_prev", "_d", "_r_g", "_travel_room"})

_LOCK = threading.Lock()
_TEMPLATES: dict[tuple, MPC] = {}


def mpc_core(context: ControlContext, settings: MPCSettings, name: str = "mpc") -> MPC:
    """An MPC for ``context`` and ``settings``, as ``MPC(context, settings, name)`` builds it,
    copied from this process's template for the same (model, settings, context)."""
    key = core_key(context, settings)
    if key is None:
        return MPC(context, settings, name=name)
    with _LOCK:
        template = _TEMPLATES.get(key)
    if template is None:
        template = MPC(context, settings, name=name)
        _freeze(template)
        with _LOCK:
            if len(_TEMPLATES) >= _MAX_TEMPLATES:
                for old in list(_TEMPLATES)[: _MAX_TEMPLATES // 2]:
                    del _TEMPLATES[old]
            template = _TEMPLATES.setdefault(key, template)
    return fresh_copy(template, context, name)


def clear() -> None:
    """Forget every template (the next core of each kind is built again)."""
    with _LOCK:
        _TEMPLATES.clear()


def fresh_copy(template: MPC, context: ControlContext, name: str) -> MPC:
    """A core that shares ``template``'s build-time arrays and owns new mutable state, as a
    core just built (never stepped, not reset) for ``context``."""
    core = object.__new__(MPC)
    core.__dict__.update({k: v for k, v in template.__dict__.items() if k not in _OWN})
    core.name = name
    core.context = context
    core._set_buffers()
    core._groups = [group.copy_for(core) for group in template._groups]
    core._fast = None if template._fast is None else template._fast.copy_for(core)
    core._times = []
    core._jw = None
    core._fallbacks = core._qp_calls = core._active_steps = 0
    core._last_time = 0.0
    core._initialised = False
    return core


def core_key(context: ControlContext, settings: MPCSettings) -> tuple | None:
    """What determines a core built for ``context`` and ``settings`` as a hashable key, or
    None when a part of it cannot be compared by value (the core is then built, not cached)."""
    parts: list[Any] = [settings]
    for f in dataclasses.fields(context):
        value = _by_value(getattr(context, f.name))
        if value is None and getattr(context, f.name) is not None:
            return None
        parts.append((f.name, value))
    key = tuple(parts)
    try:
        hash(key)
    except TypeError:
        return None
    return key


def _by_value(value: Any) -> Any:
    """A hashable stand-in for ``value`` equal exactly when the values are (None: none)."""
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    axes = getattr(value, "axes", None)
    if axes is not None and hasattr(value, "ts_s"):  # an identified PlantModel
        return (
            "model",
            type(value).__name__,
            float(value.ts_s),
            tuple(_axis_key(ax) for ax in axes),
        )
    try:
        hash(value)
    except TypeError:
        return None
    return value


def _axis_key(axis: Any) -> tuple:
    """The parts of an ARX axis that a core is built from: a, b, nk and Ts."""
    return (
        _by_value(np.asarray(axis.a)),
        _by_value(np.asarray(axis.b)),
        int(axis.nk),
        float(axis.ts_s),
    )


def _freeze(template: MPC) -> None:
    """Make the template's shared arrays read-only: a copy that wrote one would fail loudly
    rather than change every other copy."""
    for name, value in template.__dict__.items():
        if name not in _OWN and isinstance(value, np.ndarray):
            value.flags.writeable = False
