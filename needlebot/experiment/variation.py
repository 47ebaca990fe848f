"""What varies between the runs of a robustness study: the link scenario and the plant mismatch.

- :class:`ScenarioSpec`: a named link (a preset of :mod:`needlebot.link.presets`, with optional
  per-direction overrides of :class:`needlebot.link.ChannelParams` fields).
- :class:`MismatchSpec`: named plant parameters perturbed per seed within ``± spread`` of their
  nominal value; the controller's model is identified on the nominal plant, each run is on its
  seed's perturbed plant.
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from needlebot.core.checks import bounds, check_fields
from needlebot.core.config import build, to_plain
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_SPREAD
from needlebot.experiment.names import SpecError, check_name
from needlebot.link import PRESETS, ChannelParams, LinkParams, preset
from needlebot.plant import PlantParams
from needlebot.plant.drive import DriveParams

#: Plant fields that are numerics or geometry the controller is given exactly, not physics to
#: be uncertain about.
NOT_PERTURBABLE = frozenset(
    {"timestep_s", "constraint_timeconst_s", "solver_iterations", "lead_m", "gravity_m_s2"}
)


def _channel(base: ChannelParams, overrides: dict[str, Any], key: str) -> ChannelParams:
    """``base`` with ``overrides`` (ChannelParams fields) on top, checked by type and range."""
    if not overrides:
        return base
    merged = {**to_plain(base), **overrides}
    try:
        return build(ChannelParams, merged, source=f"scenario {key}", prefix=key)
    except UserError as exc:
        bad = getattr(exc, "key", "") or key
        raise SpecError(str(bad), str(exc)) from None


@dataclass(frozen=True)
class ScenarioSpec:
    """One link scenario of an experiment.

    Attributes:
        name: the scenario's name in the results (a plain name, unique in the experiment).
        preset: a named link: ``constant``, ``lan``, ``transatlantic``, ``jittery-250``,
            ``bursty-150``, ``drift-100-300`` (``docs/link.md``).
        uplink, downlink: overrides of the preset's :class:`~needlebot.link.ChannelParams`
            fields per direction (e.g. ``uplink = { loss = 0.02 }``).
    """

    name: str
    preset: str
    uplink: dict[str, Any] = field(default_factory=dict)
    downlink: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_name(self.name, "scenarios.name")
        if self.preset not in PRESETS:
            raise SpecError(
                "preset",
                f"scenarios.preset = {self.preset!r} is unknown; choose one of "
                f"{', '.join(PRESETS)}",
            )
        self.link()  # every override checked now

    def link(self) -> LinkParams:
        """The scenario's link: the preset with the overrides applied."""
        base = preset(self.preset)
        return LinkParams(
            uplink=_channel(base.uplink, self.uplink, "uplink"),
            downlink=_channel(base.downlink, self.downlink, "downlink"),
        )

    @property
    def nominal_delay_ms(self) -> float:
        """The uplink's base delay at the start (ms): the delay a controller told the delay
        (``delay_known``) is given, and the delay of the case's ``delay_ms``."""
        return float(self.link().uplink.delay_ms)


def _float_fields(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls) if f.type in ("float", float)}


def perturbable() -> list[str]:
    """Names a mismatch may perturb: PlantParams' physical float fields and ``drive.<field>``."""
    plant = sorted(_float_fields(PlantParams) - NOT_PERTURBABLE)
    return plant + [f"drive.{n}" for n in sorted(_float_fields(DriveParams))]


@dataclass(frozen=True)
class MismatchSpec:
    """Plant mismatch: each named parameter is multiplied, per seed, by a factor drawn uniformly
    from ``1 - spread .. 1 + spread`` (one generator per seed and parameter name, so adding a
    parameter leaves the others' draws as they were).

    Attributes:
        parameters: PlantParams field names, or ``drive.<DriveParams field>`` (see
            :func:`perturbable`); empty: every run on the nominal plant.
        spread: the relative half-width, 0 < spread <= 0.5.
    """

    parameters: tuple[str, ...] = ()
    spread: float = field(default=0.3, metadata=bounds(0.0, MAX_SPREAD, low_open=True))

    def __post_init__(self) -> None:
        check_fields(self, "mismatch")
        allowed = perturbable()
        for name in self.parameters:
            if name not in allowed:
                raise SpecError(
                    "parameters",
                    f"mismatch.parameters: {name!r} cannot be perturbed; choose from "
                    f"{', '.join(allowed)}",
                )
        dup = sorted({p for p in self.parameters if self.parameters.count(p) > 1})
        if dup:
            raise SpecError("parameters", f"mismatch.parameters repeats {', '.join(dup)}")

    def factors(self, seed: int) -> dict[str, float]:
        """{parameter: factor} drawn for ``seed`` (deterministic)."""
        out = {}
        for name in self.parameters:
            rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
            out[name] = float(1.0 + rng.uniform(-self.spread, self.spread))
        return out

    def check(self, plant: PlantParams) -> None:
        """Every parameter acts on ``plant``: a ``drive.`` one needs ``drive_limits``; nominal
        values must be non-zero (a factor on zero changes nothing). Errors are keyed relative to
        the experiment (``mismatch.parameters``)."""
        for name in self.parameters:
            if name.startswith("drive.") and not plant.drive_limits:
                raise SpecError(
                    "mismatch.parameters",
                    f"mismatch.parameters: {name!r} has no effect with plant.drive_limits = "
                    "false; switch the drive limits on or remove it",
                )
            if _get(plant, name) == 0.0:
                raise SpecError(
                    "mismatch.parameters",
                    f"mismatch.parameters: {name!r} is 0 on the nominal plant, so a relative "
                    "perturbation would change nothing",
                )

    def apply(self, plant: PlantParams, seed: int) -> PlantParams:
        """The plant of ``seed``: ``plant`` with each parameter times its factor."""
        if not self.parameters:
            return plant
        top: dict[str, float] = {}
        drive: dict[str, float] = {}
        for name, f in self.factors(seed).items():
            value = _get(plant, name) * f
            if name.startswith("drive."):
                drive[name.split(".", 1)[1]] = value
            else:
                top[name] = value
        try:
            if drive:
                top["drive"] = dataclasses.replace(plant.drive, **drive)  # type: ignore[assignment]
            return dataclasses.replace(plant, **top)  # type: ignore[arg-type]
        except ValueError as exc:
            raise UserError(
                f"mismatch at seed {seed}: the perturbed plant is invalid: {exc}"
            ) from None


def _get(plant: PlantParams, name: str) -> float:
    if name.startswith("drive."):
        return float(getattr(plant.drive, name.split(".", 1)[1]))
    return float(getattr(plant, name))
