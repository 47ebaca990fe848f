"""Controllers in words, for captions and table notes: what a controller is, and the delay its
prediction runs through (none, told, or learned from the link starting from an initial guess)."""

from __future__ import annotations

from needlebot.experiment.spec import ControllerSpec

#: The learned-delay MPC's default starting guess (ms), as ``MPCSettings.initial_delay_ms``.
DEFAULT_INITIAL_DELAY_MS = 300.0


def delay_mode(spec: ControllerSpec) -> str:
    """``"learned"``, ``"known"`` or ``"none"``: how the controller's prediction treats the
    command delay (registry presets included: ``mpc-delay-aware`` is told it)."""
    name = spec.registry_name
    if not name.startswith("mpc") or name == "mpc-paper":
        return "none"
    mode = spec.settings.get("delay_compensation") or (
        "known" if name == "mpc-delay-aware" else "learned"
    )
    return {"off": "none"}.get(str(mode), str(mode))


def initial_delay_ms(spec: ControllerSpec) -> float:
    """Where a learned delay starts (ms): the controller's ``initial_delay_ms``."""
    from needlebot.controllers.mpc import MPCSettings

    default = getattr(MPCSettings(), "initial_delay_ms", DEFAULT_INITIAL_DELAY_MS)
    return float(spec.settings.get("initial_delay_ms", default))


def delay_model_text(spec: ControllerSpec) -> str:
    """The delay in the controller's prediction, for a table cell: ``"none"``, ``"told"`` or
    ``"learned, from 300 ms"``."""
    mode = delay_mode(spec)
    if mode == "learned":
        return f"learned, from {initial_delay_ms(spec):g} ms"
    return {"known": "told"}.get(mode, mode)


def controller_text(spec: ControllerSpec) -> str:
    """What a controller is, in words (from its registry name and settings)."""
    name = spec.registry_name
    if name == "mpc-paper":
        return "The paper's MPC: a Δu model and a condensed QP, no model of the delay"
    if name.startswith("mpc"):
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
    if name == "pid-paper":
        return "The paper's PID (Kp = 13, Ki = 2), no model of the delay"
    if name.startswith("pid"):
        tuned = " (gains tuned on the physics)" if spec.tune or name == "pid-tuned" else ""
        return f"A PID per motor{tuned}, no model of the delay"
    if name == "open-loop":
        return "Open loop: the reference fed to the motors, no feedback"
    return f"The plug-in controller {name!r}"
