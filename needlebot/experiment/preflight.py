"""Check a whole experiment before any work: every case that will run, the controller settings,
the video and the output paths. Nothing is written when a check fails; each message names the
key, the value and the limit."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.controllers import registry
from needlebot.core.checks import whole_steps
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_SAMPLES
from needlebot.core.outputs import check_output_dir
from needlebot.experiment.assemble import case_reference, plan_target
from needlebot.experiment.caseloop import case_loop
from needlebot.experiment.pretune import tunable_info
from needlebot.experiment.spec import ExperimentConfig, cases
from needlebot.experiment.video import video_cases, video_path


def check_timing(cfg: ExperimentConfig) -> None:
    """Ts, the loop's delays and every case's delay: within limits, whole physics steps."""
    dt = cfg.plant.timestep_s
    loop = cfg.loop
    whole_steps(loop.ts_s, dt, "loop.ts_s", allow_zero=False)
    whole_steps(loop.measurement_delay_ms * 1e-3, dt, "loop.measurement_delay_ms", True)
    whole_steps(loop.measurement_jitter_ms * 1e-3, dt, "loop.measurement_jitter_ms", True)
    n = (loop.duration_s + loop.lead_in_s) / loop.ts_s
    if n > MAX_SAMPLES:
        raise UserError(
            f"loop.duration_s / loop.ts_s = {n:.3g} samples is beyond the {MAX_SAMPLES} limit"
        )
    for case in cases(cfg):
        spec = cfg.controller(case.label)
        if case.scenario:
            key = f"scenario {case.scenario!r} of {case.label!r}"
            link = cfg.scenario(case.scenario).link()
        else:
            key, link = f"delays_ms of {case.label!r}", None
        try:
            case_loop(loop, case.delay_ms, cfg.seed, spec.lead_in_s, link, spec.live_reference)
        except UserError as exc:
            raise UserError(f"{key}: {exc}") from None
        if not case.scenario:
            whole_steps(case.delay_ms * 1e-3, dt, key, allow_zero=True)


def check_references(cfg: ExperimentConfig) -> None:
    """The start and every target reachable; the paper's sines inside the travel."""
    if cfg.reference.kind == "paper-sines":
        case_reference(cfg, None)
        return
    cfg.geometry.inverse(np.asarray(cfg.reference.start_tip_mm) * 1e-3)
    for target in cfg.reference.targets_mm:
        try:
            plan_target(cfg.reference, cfg.geometry, target)
        except UserError as exc:
            raise UserError(f"reference.targets_mm {list(target)}: {exc}") from None


def check_controllers(cfg: ExperimentConfig) -> None:
    """Every controller known; its settings valid for its declared settings type; a tuned one
    tunable."""
    for spec in cfg.controllers:
        registry.check_settings(
            spec.registry_name, spec.settings, source=f"controller {spec.label!r}"
        )
        check_backend(spec.settings, spec.label)
        if spec.tune:
            tunable_info(spec)


def check_backend(settings: Mapping[str, Any], label: str) -> None:
    """A controller's QP back end (a ``backend`` setting) is installed here: an unknown one
    would otherwise fail only when the first case builds its solver, after the identification."""
    name = settings.get("backend")
    if not isinstance(name, str):
        return
    from needlebot.controllers.qp import available_backends
    from needlebot.controllers.qp.qpsolvers_backend import qpsolvers_available

    known = available_backends()
    if name not in known and name not in qpsolvers_available():
        raise UserError(
            f"controller {label!r}: settings.backend = {name!r} is not an installed QP back "
            f"end (installed: {', '.join(known)})"
        )


def check_video(cfg: ExperimentConfig, writing: bool) -> None:
    """The video's cases are cases of the experiment (checked with ``--no-video`` too); its
    path can be made (when ``writing``)."""
    if not cfg.video.cases:
        return
    try:
        path = video_path(cfg)
    except (KeyError, IndexError, ValueError) as exc:
        raise UserError(
            f"video.path = {cfg.video.path!r}: only {{name}} is filled in ({exc})"
        ) from None
    known = {(c.label, c.delay_ms) for c in cases(cfg) if c.scenario is None}
    for case in video_cases(cfg):
        if (case.label, case.delay_ms) not in known:
            raise UserError(
                f"video.cases: {case.label}@{case.delay_ms:g} is not a case of the experiment"
            )
    if writing and cfg.video.enabled:
        check_writable(path.parent, "video.path")


def check_writable(folder: Path, what: str) -> None:
    """``folder`` exists as a writable folder or can be created (no file in the way, not on a
    read-only filesystem): :func:`needlebot.core.outputs.check_output_dir`."""
    check_output_dir(folder, what)


def check_mismatch(cfg: ExperimentConfig) -> None:
    """Every seed's perturbed plant is a valid plant."""
    for seed in cfg.case_seeds:
        cfg.mismatch.apply(cfg.plant, seed)


def validate(cfg: ExperimentConfig, out: Path, video: bool) -> None:
    """Every check above, before any work."""
    check_controllers(cfg)
    check_mismatch(cfg)
    check_video(cfg, writing=video)
    check_timing(cfg)
    check_references(cfg)
    check_writable(out, "--out")
