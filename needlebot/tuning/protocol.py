"""The tuning layer's one door into the experiment layer: the protocol a study's trials run.

Everything :mod:`needlebot.tuning` needs from experiments goes through this module, and this
module uses only the experiment layer's public pieces (:mod:`needlebot.experiment.spec`,
:mod:`~needlebot.experiment.assemble`, :mod:`~needlebot.experiment.modelstore`,
:mod:`~needlebot.experiment.result`):

- :func:`load_protocol`: the ``[protocol]`` table of a tuning file, read with the experiment
  schema (plant, sensors, geometry, identification, loop, reference, delays) plus ``seeds``;
- :func:`experiment_protocol`: the protocol of an experiment's own settings (its ``tune = true``
  controllers);
- :func:`protocol_cases`: the protocol's cases (each delay x seed x tip target);
- :func:`protocol_model`: the identified plant model, once per study (cached on disk);
- :class:`CaseRunner`: runs one case with given controller settings through the experiment's
  own assembly (:func:`~needlebot.experiment.assemble.run_setup`, a fresh plant per case) and
  returns its :class:`~needlebot.experiment.result.CaseResult`, whose deterministic
  ``metrics`` are what an objective may aggregate.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from needlebot.core.config import ConfigError, build, to_dict
from needlebot.core.errors import UserError
from needlebot.experiment.assemble import (
    CaseSetup,
    build_controller,
    case_setup,
    make_plant,
    run_setup,
)
from needlebot.experiment.modelstore import cached_model
from needlebot.experiment.result import CaseResult
from needlebot.experiment.spec import Case, ControllerSpec, ExperimentConfig, VideoSpec, cases
from needlebot.experiment.variation import MismatchSpec
from needlebot.identification.arx import PlantModel

#: Label of the one controller slot of the experiment config behind a protocol.
SLOT = "tuned"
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
    """One case of a protocol: a constant command delay (ms) or a link scenario (its nominal
    delay in ``delay_ms``), a seed (noise, link draws, the plant mismatch) and, for tip-step
    references, a tip target (mm)."""

    delay_ms: float
    seed: int
    target_mm: tuple[float, float, float] | None = None
    scenario: str | None = None

    @property
    def key(self) -> str:
        """A short name, e.g. ``250ms_seed0`` or ``jittery-250_seed3``."""
        key = f"{self.scenario or f'{self.delay_ms:g}ms'}_seed{self.seed}"
        if self.target_mm is not None:
            key += "_tip_" + "_".join(f"{v:g}" for v in self.target_mm)
        return key


def _check_seeds(raw: Any, where: str) -> tuple[int, ...]:
    if (
        not isinstance(raw, list | tuple)
        or not raw
        or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in raw)
    ):
        raise UserError(f"{where} must be a non-empty list of integers >= 0, got {raw!r}")
    if len(set(raw)) != len(raw):
        raise UserError(f"{where} repeats a seed: {list(raw)}")
    return tuple(raw)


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
            {**data, "name": "tuning", "controllers": [{"label": SLOT}]},
            source=source,
            lines=lines,
            prefix=prefix,
        )
    except ConfigError as exc:
        raise UserError(str(exc)) from exc
    if raw_seeds is None:
        return Protocol(config, (config.seed,))
    return Protocol(config, _check_seeds(raw_seeds, f"{source}: '{prefix}.seeds'"))


def experiment_protocol(
    cfg: ExperimentConfig, delays_ms: Sequence[float], seeds: Sequence[int]
) -> Protocol:
    """The protocol of an experiment's own plant, loop and reference at ``delays_ms`` (ms) and
    noise ``seeds``, on the nominal plant (the experiment's controllers, link scenarios, run
    seeds, plant mismatch and video are not part of it)."""
    config = replace(
        cfg,
        name="tuning",
        controllers=(ControllerSpec(label=SLOT),),
        delays_ms=tuple(float(d) for d in delays_ms),
        seeds=(),
        scenarios=(),
        mismatch=MismatchSpec(),
        video=VideoSpec(enabled=False),
    )
    return Protocol(config, _check_seeds(list(seeds), "tune.seeds"))


def protocol_cases(protocol: Protocol) -> tuple[ProtocolCase, ...]:
    """Every case (the constant delays, then the link scenarios), delay-major then seed then
    target, in a fixed order."""
    config = replace(protocol.config, seeds=())  # the protocol's own seeds, below
    out = []
    for case in cases(config):
        for seed in protocol.seeds:
            out.append(ProtocolCase(case.delay_ms, seed, case.target_mm, case.scenario))
    return tuple(sorted(out, key=lambda c: (c.scenario is not None, c.delay_ms, c.seed)))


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
    """Runs the protocol's cases for one controller in this process, each on a fresh plant
    (the experiment's own :func:`~needlebot.experiment.assemble.run_setup`), so a case gives
    the same result as the same case of an experiment."""

    def __init__(self, protocol: Protocol, controller: str, model: PlantModel | None) -> None:
        self.protocol = protocol
        self.controller = controller
        self.model = model

    def setup(self, case: ProtocolCase, settings: Mapping[str, Any]) -> CaseSetup:
        """The experiment's frozen setup of ``case`` (its seed's plant, its scenario's link)
        with the controller built from ``settings``."""
        spec = ControllerSpec(label=SLOT, name=self.controller, settings=dict(settings))
        cfg = replace(self.protocol.config, controllers=(spec,))
        return case_setup(
            cfg, Case(SLOT, case.delay_ms, case.target_mm, case.scenario, case.seed), self.model
        )

    def check(self, settings: Mapping[str, Any]) -> None:
        """Build the controller once with ``settings``.

        Raises:
            SettingsRefusedError: a setting the controller does not have, or a bad value.
        """
        setup = self.setup(protocol_cases(self.protocol)[0], settings)
        try:
            build_controller(setup, make_plant(setup))
        except (TypeError, ValueError) as exc:
            raise SettingsRefusedError(f"controller {self.controller!r}: {exc}") from exc

    def run(self, case: ProtocolCase, settings: Mapping[str, Any]) -> CaseResult:
        """Run ``case`` with the controller built from ``settings``; ``result.error`` says why a
        run stopped early (the loop's faults are caught by ``run_setup``).

        Raises:
            SettingsRefusedError: the controller's factory refused ``settings``.
        """
        try:
            result, _ = run_setup(self.setup(case, settings))
        except (TypeError, ValueError) as exc:  # the factory's refusal (loop faults are caught)
            raise SettingsRefusedError(f"controller {self.controller!r}: {exc}") from exc
        return result
