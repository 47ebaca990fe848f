"""Controllers in words, for captions and table notes: what a controller is, and the delay its
prediction runs through (none, told, or learned from the link starting from an initial guess);
an experiment's seeds in a few words."""

from __future__ import annotations

import dataclasses

from needlebot.controllers import registry
from needlebot.experiment.spec import ControllerSpec

#: The built-in MPC presets' ``delay_compensation`` (``needlebot/controllers/builtins.py``),
#: which the registry keeps inside their factories.
PRESET_DELAY = {"mpc": "learned", "mpc-delay-aware": "known", "mpc-paper": "off"}


def _fields(spec: ControllerSpec) -> set[str]:
    """The setting names the controller declares at registration (none: free-form)."""
    settings_type = registry.info(spec.registry_name).settings_type
    if settings_type is None or not dataclasses.is_dataclass(settings_type):
        return set()
    return {f.name for f in dataclasses.fields(settings_type)}


def delay_mode(spec: ControllerSpec) -> str:
    """``"learned"``, ``"known"`` or ``"none"``: how the controller's prediction treats the
    command delay, from its ``delay_compensation`` setting (controllers without one: none)."""
    if "delay_compensation" not in _fields(spec):
        return "none"
    mode = spec.settings.get("delay_compensation") or PRESET_DELAY.get(spec.registry_name)
    if mode is None:
        settings_type = registry.info(spec.registry_name).settings_type
        mode = getattr(settings_type(), "delay_compensation", "off") if settings_type else "off"
    return {"off": "none"}.get(str(mode), str(mode))


def initial_delay_ms(spec: ControllerSpec) -> float:
    """Where a learned delay starts (ms): the controller's ``initial_delay_ms`` (its default:
    ``max_delay_ms``)."""
    from needlebot.controllers.mpc import MPCSettings
    from needlebot.controllers.mpc.settings import prior_delay_ms

    names = ("initial_delay_ms", "max_delay_ms")
    fields = {f: spec.settings[f] for f in names if f in spec.settings}
    return float(prior_delay_ms(MPCSettings(**fields)))


def delay_model_text(spec: ControllerSpec) -> str:
    """The delay in the controller's prediction, for a table cell: ``"none"``, ``"told"`` or
    ``"learned, from 500 ms"``."""
    mode = delay_mode(spec)
    if mode == "learned":
        return f"learned, from {initial_delay_ms(spec):g} ms"
    return {"known": "told"}.get(mode, mode)


def controller_text(spec: ControllerSpec) -> str:
    """What a controller is, in words (from its declared paper row and settings)."""
    row = registry.info(spec.registry_name).paper_row
    fields = _fields(spec)
    if row == "MPC":
        return "The paper's MPC: a Δu model and a condensed QP, no model of the delay"
    if row == "pid":
        return "The paper's PID (Kp = 13, Ki = 2), no model of the delay"
    if row == "reality":
        return "Open loop: the reference fed to the motors, no feedback"
    if "delay_compensation" in fields:
        mode = delay_mode(spec)
        if mode == "none":
            return "MPC on the identified ARX model, no model of the delay"
        how = (
            "predicts through the delay it is told"
            if mode == "known"
            else "learns the delay from the link's echoes (starting from "
            f"{initial_delay_ms(spec):g} ms) and predicts through it"
        )
        return f"MPC on the identified ARX model that {how}"
    if "kp" in fields:
        tuned = (
            " (gains tuned on the physics)"
            if spec.tune or spec.registry_name == "pid-tuned"
            else ""
        )
        return f"A PID per motor{tuned}, no model of the delay"
    return f"The plug-in controller {spec.registry_name!r}"


def seed_list(seeds: tuple[int, ...] | list[int]) -> str:
    """The seeds as a short list: runs of three or more consecutive seeds as ``a–b``
    (``0, 1, 2, 3, 7`` -> ``"0–3, 7"``)."""
    parts: list[str] = []
    i = 0
    while i < len(seeds):
        j = i
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        if j - i >= 2:
            parts.append(f"{seeds[i]}–{seeds[j]}")
        else:
            parts.extend(str(s) for s in seeds[i : j + 1])
        i = j + 1
    return ", ".join(parts)
