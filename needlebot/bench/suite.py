"""The MPC benchmark behind ``needlebot bench`` (issue 4, item 6).

What is measured, on the MuJoCo plant in closed loop (no rendering):

- **MPC step time** per QP back end: the wall time of ``MPC.step`` (the controller's own timer,
  :attr:`MPC.step_times_s`, which covers the state update, the unconstrained optimum, the bounds
  check, the QP solves and the projection, and nothing of the loop or the physics), over every
  step of a run tracking the paper's sine references (SPEC §6) from a start away from the
  reference, so that the first moves hit the Δu bound and the planned moves hit a bound for
  part of the run;
- the **naive** approach in the same run conditions: ``MPCSettings(naive=True)`` rebuilds the
  whole 4-axis QP and calls ``qpsolvers.solve_qp`` every step, as the authors' code did;
- the **real-time factor** (simulated s per wall s) of the physics alone (the same plant, the
  command held, no controller) and of the whole closed loop (``run_loop`` wall time, physics
  included) for the MPC (default back end) and the PID, all in the same run;
- **render_fps**: frames per second of the default look at 640 x 480, one renderer reused,
  from the median frame time (null, with the reason, where no GL back end works).

Every controller is first warmed up on a short run of its own (imports, solver set-up, caches),
then timed on a fresh plant; the warm-up run's steps are not counted.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from needlebot.bench.machine import (  # noqa: F401 - re-exported
    cli_start,
    kinematics_agreement,
    machine_description,
    physics_speed,
    render_fps,
)
from needlebot.bench.mpc_timing import summarise_us, time_mpc  # noqa: F401 - re-exported
from needlebot.bench.params import (  # noqa: F401 - re-exported
    MPC_CONTROLLER,
    PID_CONTROLLER,
    BenchError,
    BenchParams,
    bench_config,
)
from needlebot.bench.realtime import pinned_to_one_cpu, realtime_factors  # noqa: F401
from needlebot.bench.report import format_report, targets  # noqa: F401 - format_report re-exported
from needlebot.controllers.mpc import MPCSettings
from needlebot.controllers.qp import available_backends
from needlebot.experiment.modelstore import cached_model
from needlebot.experiment.spec import ExperimentConfig
from needlebot.identification.arx import PlantModel


def run_bench(
    params: BenchParams | None = None,
    model: PlantModel | None = None,
    log=print,
    render: bool = True,
) -> dict[str, Any]:
    """Run the whole benchmark; returns the JSON object of ``needlebot bench --json``.

    ``params`` defaults to ``BenchParams()``; ``model`` to the cached identified model of the
    default plant. ``log`` receives progress lines.
    """
    params = params or BenchParams()
    cfg = bench_config(params)
    if model is None:
        model = cached_model(cfg, log=log)
    backends = list(params.backends) or available_backends()
    if not backends:
        raise BenchError("no QP back end is installed")
    mpc_us, details, skipped = _time_backends(cfg, model, params, backends, log)
    heavy_us = _time_qp_heavy(cfg, model, params, list(mpc_us), log)

    n_naive = min(params.naive_steps, params.steps)
    naive_solver = MPCSettings.naive_solver
    log(f"bench: naive MPC (rebuild + qpsolvers.solve_qp/{naive_solver}, {n_naive} steps) ...")
    naive = time_mpc(cfg, model, params, MPCSettings.backend, n_steps=n_naive, naive=True)
    naive.pop("_commands")
    naive["solver"] = f"qpsolvers:{naive_solver}"

    log(f"bench: real-time factor ({params.realtime_duration_s:g} s: physics only, MPC, PID) ...")
    rtf = realtime_factors(cfg, model, params)
    log(
        "bench: physics speed, physics vs kinematics at rest"
        + (", render speed" if render else "")
        + f", the command line's start ({params.cli_start_runs} runs) ..."
    )
    physics = physics_speed()
    physics["tip_vs_kinematics_max_m"] = kinematics_agreement()
    rendering = render_fps() if render else {"fps": None, "skipped": "--no-render"}
    start = cli_start(params.cli_start_runs)

    fastest = min(mpc_us, key=lambda b: mpc_us[b]["median"])
    result: dict[str, Any] = {
        "mpc_step_us": mpc_us,
        "naive_step_us": {k: naive[k] for k in ("median", "p99", "max")},
        "realtime_factor": {k: rtf[k]["factor"] for k in ("physics_only", "mpc", "pid")},
        "render_fps": rendering["fps"],
        "cli_start_s": start["median_s"],
        "machine": machine_description(),
        "default_backend": MPCSettings.backend if MPCSettings.backend in mpc_us else fastest,
        "fastest_backend": fastest,
        "speedup_vs_naive": {b: naive["median"] / v["median"] for b, v in mpc_us.items()},
        "mpc_details": details,
        "mpc_step_us_qp_heavy": heavy_us,
        "naive_details": naive,
        "realtime_details": _realtime_details(rtf),
        "skipped_backends": skipped,
        "physics": physics,
        "render": rendering,
        "cli_start": start,
        "settings": {
            **dataclasses.asdict(params),
            "backends": backends,
            "reference": "paper sines (SPEC §6), start offset from the reference",
            "du_max_rad": params.max_motor_speed_rad_s * params.ts_s,
        },
    }
    result["targets"] = targets(result)
    return result


def _time_backends(
    cfg: ExperimentConfig, model: PlantModel, params: BenchParams, backends: list[str], log
) -> tuple[dict[str, dict[str, float]], dict[str, dict[str, Any]], dict[str, str]]:
    """(step times µs per back end, their details, the skipped back ends and why)."""
    mpc_us: dict[str, dict[str, float]] = {}
    details: dict[str, dict[str, Any]] = {}
    skipped: dict[str, str] = {}
    reference_cmd = None
    for backend in backends:
        log(f"bench: MPC with back end {backend} ({params.steps} steps) ...")
        try:
            res = time_mpc(cfg, model, params, backend)
        except Exception as exc:  # noqa: BLE001 - a broken back end is reported, not fatal
            skipped[backend] = f"{type(exc).__name__}: {exc}"
            continue
        cmds = res.pop("_commands")
        if res["fallbacks"]:
            skipped[backend] = (
                f"{res['fallbacks']} of {res['qp_solves']} QP solves failed (fallback commands)"
            )
            continue
        if reference_cmd is None:
            reference_cmd = cmds
        res["max_command_diff_rad"] = float(np.max(np.abs(cmds - reference_cmd)))
        mpc_us[backend] = {k: res[k] for k in ("median", "p99", "max")}
        details[backend] = res
    if not mpc_us:
        raise BenchError(
            "every QP back end failed: " + "; ".join(f"{b}: {why}" for b, why in skipped.items())
        )
    return mpc_us, details, skipped


def _time_qp_heavy(
    cfg: ExperimentConfig, model: PlantModel, params: BenchParams, backends: list[str], log
) -> dict[str, dict[str, Any]]:
    """The QP-heavy timing per back end (a lower motor-speed limit), {} when turned off."""
    heavy_us: dict[str, dict[str, Any]] = {}
    if params.qp_heavy_max_motor_speed_rad_s <= 0:
        return heavy_us
    heavy = dataclasses.replace(params, max_motor_speed_rad_s=params.qp_heavy_max_motor_speed_rad_s)
    for backend in backends:
        log(f"bench: QP-heavy MPC ({heavy.max_motor_speed_rad_s:g} rad/s), back end {backend} ...")
        res = time_mpc(cfg, model, heavy, backend)
        res.pop("_commands")
        heavy_us[backend] = {
            k: res[k] for k in ("median", "p99", "max", "constrained_fraction", "fallbacks")
        }
    return heavy_us


def _realtime_details(rtf: dict[str, dict[str, Any]]) -> dict[str, Any]:
    mpc, pid = rtf["mpc"], rtf["pid"]
    return {
        "physics_only": rtf["physics_only"],
        "mpc": mpc,
        "pid": pid,
        # the fastest rounds' ratios, in wall time and in this process's CPU time (what
        # other processes on a shared machine do to the wall clock drops out)
        "mpc_vs_physics_only": mpc["vs_physics_only"],
        "pid_vs_physics_only": pid["vs_physics_only"],
        "mpc_vs_physics_only_cpu": mpc["vs_physics_only_cpu"],
        "pid_vs_physics_only_cpu": pid["vs_physics_only_cpu"],
        # medians of the ratios within each round (the runs of a round share the load)
        "mpc_vs_physics_only_cpu_paired_median": mpc["vs_physics_only_cpu_paired_median"],
        "pid_vs_physics_only_cpu_paired_median": pid["vs_physics_only_cpu_paired_median"],
    }
