"""Check a whole experiment before any work: every case that will run, the controller settings,
the video and the output paths. Nothing is written when a check fails; each message names the
key, the value and the limit."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from needlebot.controllers import registry
from needlebot.core.checks import whole_steps
from needlebot.core.errors import UserError
from needlebot.core.limits import MAX_SAMPLES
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
        if spec.tune:
            tunable_info(spec)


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
    """``folder`` exists as a writable folder or can be created (no file in the way)."""
    p = Path(os.path.abspath(folder))
    while not p.exists():
        p = p.parent
    if not p.is_dir():
        raise UserError(f"{what}: {folder} cannot be created: {p} is a file")
    if not os.access(p, os.W_OK | os.X_OK):
        raise UserError(f"{what}: {folder} is not writable ({p} does not allow writing)")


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
