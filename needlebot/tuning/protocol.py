"""The tuning layer's one door into the experiment layer: the protocol a study's trials run.

Everything :mod:`needlebot.tuning` needs from experiments goes through this module, so that the
rest of the package does not depend on how experiments are built:

- :func:`load_protocol`: the ``[protocol]`` table of a tuning file, read with the experiment
  schema (plant, sensors, geometry, identification, loop, reference, delays) plus ``seeds``;
- :func:`protocol_cases`: the protocol's cases (each delay x seed x tip target);
- :func:`objective_metrics`: the deterministic case metrics an objective may use;
- :func:`protocol_model`: the identified plant model, once per study (cached on disk);
- :class:`CaseRunner`: runs one case with given controller settings and returns its metrics,
  reusing one physics plant per noise seed within a process.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from needlebot.arx import PlantModel
from needlebot.config import ConfigError, build, to_dict
from needlebot.controllers import registry
from needlebot.controllers.base import Controller
from needlebot.errors import UserError
from needlebot.experiment import (
    ExperimentConfig,
    cached_model,
    case_reference,
    cases,
    make_context,
    make_plant,
)
from needlebot.kinematics import AXIS_NAMES
from needlebot.loop import LoopError, run_loop
from needlebot.metrics import step_metrics, tracking_metrics
from needlebot.plant import Plant

#: Label of the one controller slot of the experiment config behind a protocol.
_SLOT = "tuned"
#: Experiment keys that are not part of a protocol (the tuning file says them elsewhere).
_NOT_PROTOCOL = ("name", "description", "controllers", "video", "jobs", "authors_reference")


class SettingsRefusedError(UserError):
    """The controller's factory refused the settings (an unknown setting or a bad value)."""


@dataclass(frozen=True)
class Protocol:
    """What every trial runs: an experiment configuration (its one controller slot is filled
    per trial) and the noise seeds each delay is run at."""

    config: ExperimentConfig
    seeds: tuple[int, ...]


@dataclass(frozen=True)
class ProtocolCase:
    """One case of a protocol: a command delay (ms), a noise seed and, for tip-step references,
    a tip target (mm)."""

    delay_ms: float
    seed: int
    target_mm: tuple[float, float, float] | None = None

    @property
    def key(self) -> str:
        """A short name, e.g. ``250ms_seed0``."""
        key = f"{self.delay_ms:g}ms_seed{self.seed}"
        if self.target_mm is not None:
            key += "_tip_" + "_".join(f"{v:g}" for v in self.target_mm)
        return key


def load_protocol(
    table: Mapping[str, Any],
    *,
    source: str = "<dict>",
    lines: Mapping[str, int] | None = None,
    prefix: str = "protocol",
) -> Protocol:
    """Build a :class:`Protocol` from the ``[protocol]`` table of a tuning file.

    Raises:
        UserError: an unknown key, a wrong type or value (naming the key and its line), or a key
            that belongs to an experiment but not to a protocol.
    """
    data = dict(table)
    for key in _NOT_PROTOCOL:
        if key in data:
            line = (lines or {}).get(f"{prefix}.{key}")
            where = f"{source}:{line}" if line else source
            raise UserError(f"{where}: '{prefix}.{key}' is not part of a tuning protocol")
    raw_seeds = data.pop("seeds", None)
    try:
        config = build(
            ExperimentConfig,
            {**data, "name": "tuning", "controllers": [{"label": _SLOT}]},
            source=source,
            lines=lines,
            prefix=prefix,
        )
    except ConfigError as exc:
        raise UserError(str(exc)) from exc
    if raw_seeds is None:
        seeds: tuple[int, ...] = (config.seed,)
    else:
        if (
            not isinstance(raw_seeds, list)
            or not raw_seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) for s in raw_seeds)
        ):
            raise UserError(
                f"{source}: '{prefix}.seeds' must be a non-empty list of integers, "
                f"got {raw_seeds!r}"
            )
        seeds = tuple(raw_seeds)
        if len(set(seeds)) != len(seeds):
            raise UserError(f"{source}: '{prefix}.seeds' repeats a seed: {list(seeds)}")
    return Protocol(config, seeds)


def protocol_cases(protocol: Protocol) -> tuple[ProtocolCase, ...]:
    """Every case, delay-major then seed then target, in a fixed order."""
    out = []
    for case in cases(protocol.config):
        for seed in protocol.seeds:
            out.append(ProtocolCase(case.delay_ms, seed, case.target_mm))
    return tuple(sorted(out, key=lambda c: (c.delay_ms, c.seed)))


def objective_metrics(protocol: Protocol) -> tuple[str, ...]:
    """The case metrics an objective may aggregate (deterministic ones; no timings)."""
    names = ["ya_error_std_cm", "ya_error_var_cm2", "tip_rms_mm", "tip_max_mm"]
    for axis in AXIS_NAMES:
        names += [f"{axis}_rms_mm", f"{axis}_max_mm"]
    if protocol.config.reference.kind == "tip-steps":
        names += ["settle_time_s", "overshoot_pct", "static_tip_error_mm"]
    return tuple(names)


def protocol_record(protocol: Protocol) -> dict[str, Any]:
    """The protocol as plain data (for study.json and the definition's hash)."""
    plain = to_dict(protocol.config)
    for key in (*_NOT_PROTOCOL, "settle_tolerance_m"):
        plain.pop(key, None)
    return {**plain, "seeds": list(protocol.seeds)}


def protocol_model(
    protocol: Protocol, needs_model: bool, log: Callable[[str], None] = print
) -> PlantModel | None:
    """The identified model of the protocol's plant when the controller needs one (identified
    once, then reused from the model cache), else None."""
    return cached_model(protocol.config, log=log) if needs_model else None


class CaseRunner:
    """Runs the protocol's cases for one controller in this process.

    One physics plant per noise seed is built on first use and reused: every run resets it at
    rest and reseeds its encoder noise, so a case gives the same result as on a fresh plant.
    """

    def __init__(self, protocol: Protocol, controller: str, model: PlantModel | None) -> None:
        self.protocol = protocol
        self.controller = controller
        self.model = model
        self._plants: dict[int, Plant] = {}

    def _config(self, seed: int) -> ExperimentConfig:
        return dataclasses.replace(self.protocol.config, seed=seed)

    def _plant(self, seed: int) -> Plant:
        plant = self._plants.get(seed)
        if plant is None:
            plant = self._plants[seed] = make_plant(self._config(seed))
        plant.rng = np.random.default_rng(seed)  # the same noise as a fresh plant's
        return plant

    def _controller(
        self, cfg: ExperimentConfig, plant: Plant, delay_ms: float, settings: Mapping[str, Any]
    ) -> Controller:
        ctx = make_context(cfg, plant, self.model, delay_ms)
        try:
            return registry.create(self.controller, ctx, **dict(settings))
        except (TypeError, ValueError) as exc:
            raise SettingsRefusedError(f"controller {self.controller!r}: {exc}") from exc

    def check(self, settings: Mapping[str, Any]) -> None:
        """Build the controller once with ``settings``.

        Raises:
            SettingsRefusedError: a setting the controller does not have, or a bad value.
        """
        case = protocol_cases(self.protocol)[0]
        self._controller(self._config(case.seed), self._plant(case.seed), case.delay_ms, settings)

    def run(self, case: ProtocolCase, settings: Mapping[str, Any]) -> dict[str, Any]:
        """Run ``case`` with the controller built from ``settings``; returns its metrics (see
        :func:`objective_metrics`) and ``error`` (None, or why the run stopped early).

        Raises:
            SettingsRefusedError: the controller refused ``settings``.
        """
        cfg = self._config(case.seed)
        plant = self._plant(case.seed)
        ctrl = self._controller(cfg, plant, case.delay_ms, settings)
        ref, q0, tip_target = case_reference(cfg, case.target_mm)
        params = dataclasses.replace(cfg.loop, command_delay_ms=case.delay_ms, seed=case.seed)
        error = None
        try:
            log = run_loop(plant, ctrl, ref, params, q0_m=q0)
        except LoopError as exc:
            log, error = exc.log, str(exc)
        out: dict[str, Any] = {"error": error}
        if len(log.t_s) > 1:
            out.update(tracking_metrics(log, cfg.geometry))
            if tip_target is not None:
                out.update(step_metrics(log, tip_target, cfg.settle_tolerance_m))
        return out
