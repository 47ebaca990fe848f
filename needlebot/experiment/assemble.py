"""Build and run one case: plant + control context + controller + reference.

The one place a run is put together (the experiment's workers, ``needlebot reach``, the bench
and the video all come here). :class:`CaseSetup` is everything that determines a case's result;
it is a frozen dataclass, pickled to the worker processes and hashed for the resume key.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from needlebot.controllers import registry
from needlebot.controllers.base import ControlContext, Controller
from needlebot.core.config import to_plain
from needlebot.experiment.caseloop import case_loop
from needlebot.experiment.result import (
    DEFAULT_TIMING_STATS,
    CaseResult,
    split_metrics,
    split_stats,
)
from needlebot.experiment.spec import (
    Case,
    ControllerSpec,
    ExperimentConfig,
    ReferenceSpec,
)
from needlebot.identification.arx import PlantModel
from needlebot.kinematics import Geometry
from needlebot.link import LinkParams
from needlebot.loop import LoopError, LoopLog, LoopParams, run_loop
from needlebot.loop.metrics import static_tip_error_mm, step_metrics, tracking_metrics
from needlebot.loop.reference import check_reference, hold, paper_sines, sample_times
from needlebot.plant import Plant, PlantParams, SensorParams

Observer = Callable[[Plant, int, float], None]


@dataclass(frozen=True)
class CaseSetup:
    """Everything one case's result depends on (and nothing else: not ``jobs``, not the
    description, not the other controllers).

    Attributes:
        seed: the case's seed (sensor noise, loop and link draws).
        plant: the plant the case runs on (perturbed by the experiment's mismatch for this
            seed); the model was identified on the nominal plant.
        link: the scenario's link, or None for a constant delay (``case.delay_ms``).
        mismatch: {parameter: factor} applied to the nominal plant.
    """

    case: Case
    controller: ControllerSpec
    seed: int
    geometry: Geometry
    plant: PlantParams
    sensors: SensorParams
    loop: LoopParams
    reference: ReferenceSpec
    settle_tolerance_m: float
    model: PlantModel | None = None
    tuned: dict[str, Any] = field(default_factory=dict)
    link: LinkParams | None = None
    mismatch: dict[str, float] = field(default_factory=dict)

    def key_data(self) -> dict[str, Any]:
        """Plain data for the resume key (the model by its parameters)."""
        plain = {
            name: to_plain(getattr(self, name))
            for name in (
                "case",
                "controller",
                "seed",
                "geometry",
                "plant",
                "sensors",
                "loop",
                "reference",
                "settle_tolerance_m",
                "tuned",
                "link",
                "mismatch",
            )
        }
        plain["model"] = None if self.model is None else self.model.to_dict()
        plain["controller_defaults"] = controller_defaults(self.controller.registry_name)
        return plain

    @property
    def settings(self) -> dict[str, Any]:
        """The controller's settings with tuned values (if any) on top."""
        return {**self.controller.settings, **self.tuned}

    def loop_params(self) -> LoopParams:
        c = self.controller
        return case_loop(
            self.loop, self.case.delay_ms, self.seed, c.lead_in_s, self.link, c.live_reference
        )

    @property
    def known_delay_ms(self) -> float | None:
        """The delay the controller is told (``delay_known``), or None: it learns the delay from
        the link."""
        return self.case.delay_ms if self.controller.delay_known else None


def controller_defaults(name: str) -> dict[str, Any]:
    """What a controller's result depends on beyond its settings as written: its settings
    type's defaults and its preset's values (a new default must not resume old results)."""
    info = registry.info(name)
    out: dict[str, Any] = {"preset": to_plain(getattr(info.factory, "preset", {}))}
    settings_type = info.settings_type
    if settings_type is not None and dataclasses.is_dataclass(settings_type):
        out["settings_type"] = to_plain(settings_type())
    return out


def case_setup(
    cfg: ExperimentConfig,
    case: Case,
    model: PlantModel | None = None,
    tuned: dict[str, dict] | None = None,
) -> CaseSetup:
    """The :class:`CaseSetup` of ``case`` in ``cfg`` (``tuned``: label -> tuned settings): its
    seed, its seed's perturbed plant and its scenario's link."""
    spec = cfg.controller(case.label)
    seed = cfg.case_seeds[0] if case.seed is None else case.seed
    return CaseSetup(
        case=case,
        controller=spec,
        seed=seed,
        geometry=cfg.geometry,
        plant=cfg.mismatch.apply(cfg.plant, seed),
        sensors=cfg.sensors,
        loop=cfg.loop,
        reference=cfg.reference,
        settle_tolerance_m=cfg.settle_tolerance_m,
        model=model,
        tuned=dict((tuned or {}).get(case.label, {})),
        link=cfg.scenario(case.scenario).link() if case.scenario else None,
        mismatch=cfg.mismatch.factors(seed),
    )


def make_plant(cfg: ExperimentConfig | CaseSetup) -> Plant:
    """A fresh physics plant, its sensor noise seeded from the experiment's (or the case's)
    seed; a case's plant is its perturbed one."""
    return Plant(params=cfg.plant, geometry=cfg.geometry, sensors=cfg.sensors, seed=cfg.seed)


def make_context(
    cfg: ExperimentConfig | CaseSetup,
    plant: Plant,
    model: PlantModel | None,
    delay_ms: float | None,
) -> ControlContext:
    """The controller's view of the plant: Ts (s), geometry, limits (rad), model, and the delay
    (s) when the controller is told it (None: it is not)."""
    u_min, u_max = plant.u_limits_rad()
    return ControlContext(
        ts_s=cfg.loop.ts_s,
        geometry=cfg.geometry,
        m_per_rad=plant.m_per_rad,
        model=model,
        delay_s=None if delay_ms is None else delay_ms * 1e-3,  # type: ignore[arg-type]
        u_min_rad=u_min,
        u_max_rad=u_max,
        max_motor_speed_rad_s=plant.params.max_motor_speed_rad_s,
    )


def plan_target(reference: ReferenceSpec, geometry: Geometry, target_mm: Any) -> np.ndarray:
    """Block coordinates q (4,) (m) for a tip target (mm): along the entry line when given."""
    tip = np.asarray(target_mm, dtype=float) * 1e-3
    if reference.entry_mm:
        return geometry.inverse_line(np.asarray(reference.entry_mm, dtype=float) * 1e-3, tip)
    return geometry.inverse(tip)


def case_reference(
    cfg: ExperimentConfig | CaseSetup, target_mm: tuple[float, float, float] | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(reference (N, 4) m, start q (4,) m, tip target (3,) m or None) for a case. With an
    entry line, the tip target is the planned tip on that line."""
    t = sample_times(cfg.loop.duration_s, cfg.loop.ts_s)
    g, r = cfg.geometry, cfg.reference
    if r.kind == "paper-sines":
        ref = paper_sines(t, r.amplitude_m, r.clip_m)
        if r.hold_s > 0:
            ref[hold_start(cfg) :] = ref[hold_start(cfg)]
        return check_reference(ref, g), ref[0], None
    start_q = g.inverse(np.asarray(r.start_tip_mm) * 1e-3)
    q = plan_target(r, g, target_mm)
    # along an entry line the tip ends where the needle's length puts it on that line
    tip = g.forward(q) if r.entry_mm else np.asarray(target_mm, dtype=float) * 1e-3
    return hold(q, len(t)), start_q, tip


def hold_start(cfg: ExperimentConfig | CaseSetup) -> int:
    """Sample index at which a paper-sines reference's final hold (``reference.hold_s``)
    starts."""
    return int(round((cfg.loop.duration_s - cfg.reference.hold_s) / cfg.loop.ts_s))


def hold_metrics(log: LoopLog, setup: CaseSetup) -> dict[str, float]:
    """Of a run whose reference holds still for its last ``reference.hold_s``: Table 1's figure
    over the sines only (``t <= duration - hold``, as Table 1's runs), and
    ``tip_settling_error_mm``, the largest tip error over the hold's second half (the tip is
    still settling then: not a static error)."""
    sines_end_s = setup.loop.duration_s - setup.reference.hold_s
    sines = log.t_s <= sines_end_s + 1e-9
    err_cm = (log.reference_m[sines, 1] - log.blocks_m[sines, 1]) * 100.0
    std = float(np.std(err_cm, ddof=1))
    settling_from_s = setup.loop.duration_s - setup.reference.hold_s / 2
    return {
        "ya_error_std_cm": std,
        "ya_error_var_cm2": std**2,
        "tip_settling_error_mm": static_tip_error_mm(log, setup.geometry, settling_from_s),
    }


def build_controller(setup: CaseSetup, plant: Plant) -> Controller:
    """The case's controller, built for its context with its (tuned) settings."""
    ctx = make_context(setup, plant, setup.model, setup.known_delay_ms)
    return registry.create(setup.controller.registry_name, ctx, **setup.settings)


def run_setup(setup: CaseSetup, observer: Observer | None = None) -> tuple[CaseResult, LoopLog]:
    """Run one case. A run that fails mid-way (LoopError) returns what it recorded, with
    ``error`` set in the result."""
    plant = make_plant(setup)
    ctrl = build_controller(setup, plant)
    ref, q0, tip_target = case_reference(setup, setup.case.target_mm)
    error = None
    try:
        log = run_loop(plant, ctrl, ref, setup.loop_params(), q0_m=q0, observer=observer)
    except LoopError as exc:
        log, error = exc.log, str(exc)
    metrics: dict[str, float] = {}
    timing: dict[str, float] = {}
    if len(log.t_s) > 1:
        metrics, timing = split_metrics(tracking_metrics(log, setup.geometry))
        if tip_target is not None:
            metrics.update(step_metrics(log, tip_target, setup.settle_tolerance_m))
        if setup.reference.hold_s > 0:
            metrics.update(hold_metrics(log, setup))
        metrics.update({f"mismatch_{k}": v for k, v in setup.mismatch.items()})
    timing_names = frozenset(getattr(ctrl, "timing_stats", DEFAULT_TIMING_STATS))
    stats, stat_times = split_stats(log.stats, timing_names)
    timing.update(stat_times)
    timing["wall_time_s"] = log.wall_time_s
    result = CaseResult(
        controller=setup.case.label,
        registry_name=setup.controller.registry_name,
        delay_ms=setup.case.delay_ms,
        scenario=setup.case.scenario,
        seed=setup.seed,
        error=error,
        samples=len(log.t_s),
        target_mm=setup.case.target_mm,
        metrics=metrics,
        controller_stats=stats,
        timing=timing,
    )
    return result, log


def run_case(
    cfg: ExperimentConfig,
    case: Case,
    model: PlantModel | None,
    tuned: dict[str, dict] | None = None,
    observer: Observer | None = None,
) -> tuple[CaseResult, LoopLog]:
    """Run ``case`` of ``cfg`` (see :func:`run_setup`)."""
    return run_setup(case_setup(cfg, case, model, tuned), observer)
