"""The ``ct target`` workflow: register the planning CT, map the image target (and entry) to
the robot, plan, drive the physics there with the project's reach machinery (the experiment
layer's one loop), and, given the scene's truth, scan the needle where it really is and split
the targeting error into its registration, control and imaging parts.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from needlebot.core.errors import UserError
from needlebot.ct import rigid
from needlebot.ct.confirm import (
    NeedleParams,
    confirmation_grid,
    find_needle,
    needle_pose_lps,
    render_confirmation,
)
from needlebot.ct.phantom import PhantomParams, Scene
from needlebot.ct.register import Registration
from needlebot.link import LinkParams

_PHANTOM = PhantomParams()
_NEEDLE = NeedleParams()


@dataclass(frozen=True)
class DriveSpec:
    """How the physics is driven: controller name, link, noise seed, simulated time (s)."""

    controller: str = "mpc"
    link: LinkParams = LinkParams()
    seed: int = 0
    duration_s: float = 2.0
    settle_tolerance_mm: float = 0.05


def _lps(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.2f}" for v in p) + ")"


def plan(
    reg: Registration, target_lps_mm: np.ndarray, entry_lps_mm: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Robot-frame target and entry (mm) of image points, and the planned joint position q (m).

    Raises:
        UserError: the target (or the line) is out of the robot's reach; the message gives the
            image point, where it is in the robot frame and the limit.
    """
    from needlebot.kinematics import Geometry, UnreachableError

    target_r = reg.to_robot(target_lps_mm)
    entry_r = None if entry_lps_mm is None else reg.to_robot(entry_lps_mm)
    geometry = Geometry()
    try:
        if entry_r is None:
            q = geometry.inverse(target_r * 1e-3)
        else:
            q = geometry.inverse_line(entry_r * 1e-3, target_r * 1e-3)
    except UnreachableError as exc:
        what = "target" if entry_r is None else "needle path to the target"
        raise UserError(
            f"{what} LPS {_lps(target_lps_mm)} mm is robot {_lps(target_r)} mm: unreachable: {exc}"
        ) from None
    return target_r, entry_r, q


def drive(tip_mm: np.ndarray, entry_mm: np.ndarray | None, spec: DriveSpec, *, quiet: bool = True):  # type: ignore[no-untyped-def]
    """Drive the plant to ``tip_mm`` (robot mm; with ``entry_mm``: along that line) as
    ``needlebot reach`` does; returns (CaseResult, LoopLog, planned tip (3,) m)."""
    from needlebot.controllers import registry
    from needlebot.experiment.assemble import case_reference, run_case
    from needlebot.experiment.modelstore import ModelInputs, cached_model
    from needlebot.experiment.preflight import check_references, check_timing
    from needlebot.experiment.run import needs_model
    from needlebot.experiment.spec import Case, ControllerSpec, ExperimentConfig, ReferenceSpec
    from needlebot.loop import LoopParams

    registry.info(spec.controller)
    tip = (float(tip_mm[0]), float(tip_mm[1]), float(tip_mm[2]))
    entry: tuple[float, ...] = () if entry_mm is None else tuple(float(v) for v in entry_mm)
    cfg = ExperimentConfig(
        name="ct-target",
        controllers=(ControllerSpec(label=spec.controller),),
        seed=spec.seed,
        delays_ms=(0.0,),  # the delay is in the link, not told to the controller
        loop=LoopParams(duration_s=spec.duration_s, link=spec.link),
        reference=ReferenceSpec(kind="tip-steps", targets_mm=(tip,), entry_mm=entry),
        settle_tolerance_m=spec.settle_tolerance_mm * 1e-3,
    )
    check_references(cfg)
    check_timing(cfg)
    model = None
    if needs_model(cfg):
        log = (lambda msg: None) if quiet else print
        model = cached_model(dataclasses.replace(ModelInputs.of(cfg), seed=0), log=log)
    summary, log_ = run_case(cfg, Case(spec.controller, 0.0, tip), model)
    planned = case_reference(cfg, tip)[2]
    assert planned is not None
    return summary, log_, np.asarray(planned, dtype=float)


def measure(
    scene: Scene,
    reg: Registration,
    planned_tip_robot_mm: np.ndarray,
    tip_robot_m: np.ndarray,
    pivot_b_robot_m: np.ndarray,
    spacing_mm: tuple[float, float, float],
    params: PhantomParams = _PHANTOM,
    needle: NeedleParams = _NEEDLE,
    seed: int = 0,
    out: Path | None = None,
) -> dict:
    """Confirmation scan of the needle in its physical pose and the error budget (mm); with
    ``out``, the scan is written there as a DICOM series and its slice image beside it
    (``confirm.png``).

    The aim in the image is the planned tip mapped through the registration. Parts (vectors
    that add up): registration = true image of the planned tip - the aim; control = true image
    of the physics tip - true image of the planned tip; imaging = the tip found in the
    confirmation scan - the true image of the physics tip.
    """
    aim = reg.to_lps(planned_tip_robot_mm)
    tip_true, axis_true = needle_pose_lps(scene, tip_robot_m, pivot_b_robot_m)
    planned_true = rigid.apply(scene.robot_to_lps_mm, planned_tip_robot_mm)
    grid = confirmation_grid(tip_true, axis_true, spacing_mm, needle)
    volume = render_confirmation(scene, tip_true, axis_true, grid, params, needle, seed)
    if out is not None:
        from needlebot.ct.dicom import write_series

        write_series(volume, out, description="needlebot confirmation", seed=seed)
    # the needle was inserted along the planned axis (robot -z side of block b), as planned
    planned_axis = reg.to_lps(planned_tip_robot_mm) - reg.to_lps(
        np.array([*(pivot_b_robot_m[:2] * 1e3), 0.0])
    )
    found = find_needle(volume, planned_axis)
    if out is not None:
        from needlebot.ct.figures import confirm_png

        confirm_png(volume, tip_true, found.tip_lps_mm, out.parent / "confirm.png")
    angle = float(np.degrees(np.arccos(np.clip(found.axis_lps @ axis_true, -1.0, 1.0))))
    return {
        "aim_lps_mm": aim.tolist(),
        "tip_true_lps_mm": tip_true.tolist(),
        "tip_image_lps_mm": found.tip_lps_mm.tolist(),
        "axis_image_lps": found.axis_lps.tolist(),
        "axis_error_deg": angle,
        "error_true_mm": float(np.linalg.norm(tip_true - aim)),
        "error_image_mm": float(np.linalg.norm(found.tip_lps_mm - aim)),
        "error_parts_mm": {
            "registration": float(np.linalg.norm(planned_true - aim)),
            "control": float(np.linalg.norm(tip_true - planned_true)),
            "imaging": float(np.linalg.norm(found.tip_lps_mm - tip_true)),
        },
        "confirm_shape": list(grid.shape),
    }
