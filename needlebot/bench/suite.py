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
import importlib.metadata
import math
import os
import platform
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.bench.report import format_report, targets  # noqa: F401 - format_report re-exported
from needlebot.controllers import registry
from needlebot.controllers.mpc import MPCSettings
from needlebot.controllers.mpc.settings import DEFAULT_MOTOR_SPEED_RAD_S
from needlebot.controllers.qp import available_backends
from needlebot.core.errors import UserError
from needlebot.experiment.assemble import make_context, make_plant
from needlebot.experiment.modelstore import cached_model
from needlebot.experiment.spec import ControllerSpec, ExperimentConfig
from needlebot.identification.arx import PlantModel
from needlebot.loop import LoopParams, run_loop
from needlebot.loop.reference import paper_sines, sample_times
from needlebot.plant import Plant

#: The MPC controller of the benchmark (registry name) and the PID it is compared with.
MPC_CONTROLLER = "mpc"
PID_CONTROLLER = "pid"


class BenchError(UserError):
    """Bad benchmark parameters."""


@dataclass(frozen=True)
class BenchParams:
    """What the benchmark runs (SI units).

    Attributes:
        steps: timed MPC steps per back end (the run lasts ``(steps - 1) * ts_s``).
        naive_steps: timed steps of the naive approach (slow: tens of ms per step); at most
            ``steps``.
        warmup_steps: steps of the warm-up run before each timed run (not counted).
        ts_s: control period (s).
        np_steps, nc_steps: prediction and control horizons.
        max_motor_speed_rad_s: the motor-speed limit that sets the Δu bound (rad/s).
        start_offset_m: start of the blocks (m, x_a, y_a, x_b, y_b) relative to the reference's
            first row: the run begins with a move at the Δu bound.
        amplitude_m, clip_m: the paper's sine references (SPEC §6).
        backends: QP back ends to time; empty: every back end installed here.
        realtime_duration_s: simulated time of each real-time-factor run (s).
        realtime_repeats: rounds of real-time-factor runs (physics only, MPC, PID in turn);
            the fastest round of each is reported, and the median of the ratios per round.
        qp_heavy_max_motor_speed_rad_s: a second, QP-heavy timing per back end with this lower
            motor-speed limit (rad/s), so that the Δu bound is active in most steps and the back
            ends are compared where they work; 0 skips it.
    """

    steps: int = 1201
    naive_steps: int = 300
    warmup_steps: int = 50
    ts_s: float = 0.01
    np_steps: int = 60
    nc_steps: int = 30
    max_motor_speed_rad_s: float = DEFAULT_MOTOR_SPEED_RAD_S
    start_offset_m: tuple[float, float, float, float] = (0.01, -0.01, -0.01, 0.01)
    amplitude_m: float = 0.0185
    clip_m: float = 0.02
    backends: tuple[str, ...] = ()
    realtime_duration_s: float = 10.0
    qp_heavy_max_motor_speed_rad_s: float = 110.0
    realtime_repeats: int = 15

    def __post_init__(self) -> None:
        if not isinstance(self.realtime_repeats, int) or self.realtime_repeats < 1:
            raise BenchError(
                f"realtime_repeats must be an integer >= 1, got {self.realtime_repeats!r}"
            )
        for name in ("steps", "naive_steps", "warmup_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < (0 if name == "warmup_steps" else 2):
                low = 0 if name == "warmup_steps" else 2
                raise BenchError(f"{name} must be an integer >= {low}, got {value!r}")
        if not (self.ts_s > 0 and math.isfinite(self.ts_s)):
            raise BenchError(f"ts_s must be positive, got {self.ts_s!r}")
        if not (self.realtime_duration_s > 0 and math.isfinite(self.realtime_duration_s)):
            raise BenchError(
                f"realtime_duration_s must be positive, got {self.realtime_duration_s!r}"
            )
        if len(self.start_offset_m) != 4:
            raise BenchError(f"start_offset_m needs 4 values, got {len(self.start_offset_m)}")


# ------------------------------------------------------------------ the model
def bench_config(params: BenchParams) -> ExperimentConfig:
    """The experiment settings of the benchmark runs: the default plant, noise-free encoders
    (quantised), seed 0 — the same plant as ``needlebot reach``, so the cached model is shared."""
    return ExperimentConfig(
        name="bench",
        controllers=(ControllerSpec(label=MPC_CONTROLLER),),
        seed=0,
        loop=LoopParams(ts_s=params.ts_s),
    )


# ------------------------------------------------------------------ single measurements
def _reference(params: BenchParams, n_steps: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(reference (n_steps, 4) m, start q (4,) m, duration s) of a run of ``n_steps`` samples."""
    duration = (n_steps - 1) * params.ts_s
    ref = paper_sines(sample_times(duration, params.ts_s), params.amplitude_m, params.clip_m)
    q0 = np.clip(
        ref[0] + np.asarray(params.start_offset_m, dtype=float), -params.clip_m, params.clip_m
    )
    return ref, q0, duration


def _mpc_settings(params: BenchParams, **extra: Any) -> dict[str, Any]:
    return {
        "np_steps": params.np_steps,
        "nc_steps": params.nc_steps,
        "max_motor_speed_rad_s": params.max_motor_speed_rad_s,
        **extra,
    }


def _run(
    cfg: ExperimentConfig,
    model: PlantModel | None,
    name: str,
    settings: dict[str, Any],
    params: BenchParams,
    n_steps: int,
    ctrl=None,
):
    """One closed-loop run of ``n_steps`` samples on a fresh plant; returns
    (controller, log, (wall time, CPU time of this process) of run_loop in s). ``ctrl`` reuses
    a (warmed-up) controller."""
    plant = make_plant(cfg)
    if ctrl is None:
        ctx = make_context(cfg, plant, model, 0.0)
        ctrl = registry.create(name, ctx, **settings)
    ref, q0, duration = _reference(params, n_steps)
    loop = dataclasses.replace(cfg.loop, duration_s=duration, command_delay_ms=0.0)
    t0, c0 = time.perf_counter(), time.process_time()
    log = run_loop(plant, ctrl, ref, loop, q0_m=q0)
    return ctrl, log, (time.perf_counter() - t0, time.process_time() - c0)


def _warm(cfg, model, name, settings, params):
    """A controller built and run for ``warmup_steps`` (or 2) steps."""
    ctrl, _, _ = _run(cfg, model, name, settings, params, max(params.warmup_steps, 2))
    return ctrl


def summarise_us(times_s: np.ndarray) -> dict[str, float]:
    """{"median", "p99", "max"} of step times given in s, in µs."""
    t = np.asarray(times_s, dtype=float) * 1e6
    if t.size == 0:
        raise BenchError("no step times to summarise")
    return {
        "median": float(np.median(t)),
        "p99": float(np.percentile(t, 99)),
        "max": float(t.max()),
    }


def time_mpc(
    cfg: ExperimentConfig,
    model: PlantModel,
    params: BenchParams,
    backend: str,
    n_steps: int | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """Step times (µs) of the MPC with QP back end ``backend`` over ``n_steps`` (default
    ``params.steps``) closed-loop steps, plus the bound activity of the run.

    Returns {"median", "p99", "max" (µs), "mean" (µs), "steps", "constrained_fraction" (steps
    whose planned moves hit a bound, so a QP was solved), "first_move_at_du_bound_fraction"
    (steps whose applied move is at the Δu bound), "qp_solves", "fallbacks"}.
    """
    n = params.steps if n_steps is None else n_steps
    settings = _mpc_settings(params, backend=backend, **extra)
    ctrl = _warm(cfg, model, MPC_CONTROLLER, settings, params)
    ctrl, log, _ = _run(cfg, model, MPC_CONTROLLER, settings, params, n, ctrl=ctrl)
    times = np.asarray(ctrl.step_times_s)
    stats = ctrl.stats()
    steps = max(float(stats["steps"]), 1.0)
    du = np.abs(np.diff(log.command_sent_rad, axis=0))
    du_max = params.max_motor_speed_rad_s * params.ts_s
    at_bound = np.any(du >= du_max * (1 - 1e-9), axis=1)
    return {
        **summarise_us(times),
        "mean": float(times.mean() * 1e6),
        "steps": int(len(times)),
        "constrained_fraction": float(stats["constrained_steps"]) / steps,
        "first_move_at_du_bound_fraction": float(at_bound.mean()) if len(at_bound) else 0.0,
        "qp_solves": int(stats["qp_solves"]),
        "fallbacks": int(stats["fallbacks"]),
        "_commands": log.command_sent_rad,
    }


def machine_description() -> str:
    """Platform, CPU model, core count and the versions that matter for the timings."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = [f"python {platform.python_version()}", f"numpy {np.__version__}"]
    for dist in ("scipy", "mujoco", "daqp", "osqp", "qpsolvers"):
        try:
            versions.append(f"{dist} {importlib.metadata.version(dist)}")
        except importlib.metadata.PackageNotFoundError:
            pass
    return f"{platform.platform()}; {cpu}; {os.cpu_count()} cores; " + ", ".join(versions)


# ------------------------------------------------------------------ the whole benchmark
def physics_speed(n_steps: int = 20000) -> dict[str, float]:
    """Physics steps per wall second of the full plant model: in batches of 1000 with
    ``mj_step(nstep=...)`` (``Plant.step(1000)``) and from a Python loop of single steps."""
    plant = Plant()
    plant.reset(np.zeros(4))
    plant.step(1000)  # warm-up
    t0 = time.perf_counter()
    for _ in range(n_steps // 1000):
        plant.step(1000)
    batched = (n_steps // 1000) * 1000 / (time.perf_counter() - t0)
    n_single = n_steps // 4
    t0 = time.perf_counter()
    for _ in range(n_single):
        plant.step(1)
    single = n_single / (time.perf_counter() - t0)
    return {"steps_per_s": batched, "steps_per_s_single": single, "timestep_s": plant.timestep_s}


def kinematics_agreement(n_poses: int = 20, seed: int = 0, settle_s: float = 0.3) -> float:
    """Max distance (m) between the physics tip site and ``Geometry.forward`` of the simulated
    carriages, over random poses at rest (reset, hold, settle)."""
    plant = Plant()
    rng = np.random.default_rng(seed)
    worst = 0.0
    for q in rng.uniform(-0.9, 0.9, size=(n_poses, 4)) * plant.geometry.q_max:
        plant.reset(q)
        plant.step(int(round(settle_s / plant.timestep_s)))
        tip = plant.tip_m()
        worst = max(worst, float(np.linalg.norm(tip - plant.geometry.forward(plant.blocks_m()))))
    return worst


def render_fps(n_frames: int = 90, width: int = 640, height: int = 480) -> dict[str, Any]:
    """Frames per second of :class:`needlebot.render.FrameRenderer` with the default look
    (``RenderSettings()`` at ``width`` x ``height``), one renderer reused: ``fps`` from the
    median frame time (a shared machine's noise hits single frames), ``fps_mean`` from the
    total, ``fps_cpu`` from this process's CPU time (the renderer's threads included);
    ``{"fps": None, "skipped": reason}`` where no GL back end works."""
    out: dict[str, Any] = {"fps": None, "width": width, "height": height, "frames": n_frames}
    try:
        from needlebot.render import FrameRenderer, RenderSettings

        plant = Plant()
        plant.reset(np.array([-0.01, 0.005, 0.005, -0.003]))
        settings = dataclasses.replace(RenderSettings(), width=width, height=height)
        with FrameRenderer(plant.model, settings) as renderer:
            renderer.render(plant.data)  # warm-up
            frame_s = np.empty(n_frames)
            t0, c0 = time.perf_counter(), time.process_time()
            for i in range(n_frames):
                t = time.perf_counter()
                renderer.render(plant.data)
                frame_s[i] = time.perf_counter() - t
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            out["fps"] = float(1.0 / np.median(frame_s))
            out["fps_mean"] = n_frames / wall
            out["fps_cpu"] = n_frames / cpu
            out["camera"] = renderer.camera_name
            out["backend"] = renderer.backend
    except Exception as exc:  # noqa: BLE001 - no GL here: the bench reports why and goes on
        out["fps"] = None
        out["skipped"] = f"{type(exc).__name__}: {exc}"
    return out


@contextmanager
def pinned_to_one_cpu() -> Iterator[int | None]:
    """Run the block on one CPU (the highest this process may use), as benchmark harnesses
    do: the scheduler then cannot move the process between cores in some rounds and not in
    others. Yields the CPU, or None where affinity cannot be set; restores it afterwards."""
    get = getattr(os, "sched_getaffinity", None)
    set_ = getattr(os, "sched_setaffinity", None)
    if get is None or set_ is None:
        yield None
        return
    allowed = get(0)
    cpu = max(allowed)
    try:
        set_(0, {cpu})
    except OSError:
        yield None
        return
    try:
        yield cpu
    finally:
        set_(0, allowed)


def realtime_factors(
    cfg: ExperimentConfig, model: PlantModel | None, params: BenchParams
) -> dict[str, dict[str, Any]]:
    """{"physics_only" | "mpc" | "pid": {"factor", "factors", "cpu_factor", ...}}: simulated
    seconds per wall second (and per CPU second of this process) of the physics alone (the same
    plant and start as the closed-loop runs, the command held, stepped one control period per
    call: no controller, no loop) and of whole closed-loop runs (``run_loop``, physics included,
    no rendering) with the MPC and the PID, each of ``params.realtime_duration_s``. The three
    are measured in turn, round after round (``params.realtime_repeats`` rounds, after one
    warm-up of each), so that they share the machine's load. Each factor is that of its fastest
    round (a shared machine's load only ever slows a run down); the ratios to the physics are
    of those, and also the medians of the ratios within a round. The runs are pinned to one
    CPU (:func:`pinned_to_one_cpu`); ``out["physics_only"]["pinned_cpu"]`` says which."""
    with pinned_to_one_cpu() as cpu:
        out = _realtime_rounds(cfg, model, params)
    out["physics_only"]["pinned_cpu"] = cpu
    return out


def _realtime_rounds(
    cfg: ExperimentConfig, model: PlantModel | None, params: BenchParams
) -> dict[str, dict[str, Any]]:
    plant = make_plant(cfg)
    _, q0, _ = _reference(params, 2)
    n_sub = int(round(params.ts_s / plant.timestep_s))
    periods = int(round(params.realtime_duration_s / params.ts_s))

    def physics() -> tuple[float, float, float]:
        plant.reset(q0)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(periods):
            plant.step(n_sub)
        return periods * params.ts_s, time.perf_counter() - t0, time.process_time() - c0

    n = periods + 1
    loops = {"mpc": (MPC_CONTROLLER, _mpc_settings(params)), "pid": (PID_CONTROLLER, {})}
    ctrls = {k: _warm(cfg, model, name, st, params) for k, (name, st) in loops.items()}

    def closed(key: str) -> tuple[float, float, float]:
        name, st = loops[key]
        _, log, (wall, cpu) = _run(cfg, model, name, st, params, n, ctrl=ctrls[key])
        return (len(log.t_s) - 1) * params.ts_s, wall, cpu

    measure = {"physics_only": physics, "mpc": lambda: closed("mpc"), "pid": lambda: closed("pid")}
    for fn in measure.values():  # warm-up round
        fn()
    runs: dict[str, list[tuple[float, float, float]]] = {k: [] for k in measure}
    for _ in range(params.realtime_repeats):
        for key, fn in measure.items():
            runs[key].append(fn())
    out: dict[str, dict[str, Any]] = {}
    _, base_wall, base_cpu = np.array(runs["physics_only"]).T
    best = {}
    for key, rows in runs.items():
        sim, wall, cpu = np.array(rows).T  # (rounds,) each
        # The fastest round: the load of a shared machine only ever adds time to a run.
        best[key] = (float(np.max(sim / wall)), float(np.max(sim / cpu)))
        out[key] = {
            "factor": best[key][0],
            "cpu_factor": best[key][1],
            "factors": (sim / wall).tolist(),
            "median_factor": float(np.median(sim / wall)),
        }
        if key != "physics_only":
            out[key].update(
                simulated_s=float(sim[0]),
                wall_s=float(np.min(wall)),
                vs_physics_only=best[key][0] / best["physics_only"][0],
                vs_physics_only_cpu=best[key][1] / best["physics_only"][1],
                # paired: the physics-only run of the same round over this one (equal sim time)
                vs_physics_only_paired_median=float(np.median(base_wall / wall)),
                vs_physics_only_cpu_paired_median=float(np.median(base_cpu / cpu)),
            )
    return out


def run_bench(
    params: BenchParams = BenchParams(),
    model: PlantModel | None = None,
    log=print,
    render: bool = True,
) -> dict[str, Any]:
    """Run the whole benchmark; returns the JSON object of ``needlebot bench --json``.

    ``model`` defaults to the cached identified model of the default plant. ``log`` receives
    progress lines.
    """
    cfg = bench_config(params)
    if model is None:
        model = cached_model(cfg, log=log)
    backends = list(params.backends) or available_backends()
    if not backends:
        raise BenchError("no QP back end is installed")
    default_backend = MPCSettings.backend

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
            reference_cmd = (backend, cmds)
        res["max_command_diff_rad"] = float(np.max(np.abs(cmds - reference_cmd[1])))
        mpc_us[backend] = {k: res[k] for k in ("median", "p99", "max")}
        details[backend] = res
    if not mpc_us:
        raise BenchError(
            "every QP back end failed: " + "; ".join(f"{b}: {why}" for b, why in skipped.items())
        )

    heavy_us: dict[str, dict[str, Any]] = {}
    if params.qp_heavy_max_motor_speed_rad_s > 0:
        heavy = dataclasses.replace(
            params, max_motor_speed_rad_s=params.qp_heavy_max_motor_speed_rad_s
        )
        for backend in mpc_us:
            log(
                f"bench: QP-heavy MPC ({heavy.max_motor_speed_rad_s:g} rad/s), back end "
                f"{backend} ..."
            )
            res = time_mpc(cfg, model, heavy, backend)
            res.pop("_commands")
            heavy_us[backend] = {
                k: res[k] for k in ("median", "p99", "max", "constrained_fraction", "fallbacks")
            }

    n_naive = min(params.naive_steps, params.steps)
    naive_solver = MPCSettings.naive_solver
    log(f"bench: naive MPC (rebuild + qpsolvers.solve_qp/{naive_solver}, {n_naive} steps) ...")
    naive = time_mpc(cfg, model, params, default_backend, n_steps=n_naive, naive=True)
    naive.pop("_commands")

    log(f"bench: real-time factor ({params.realtime_duration_s:g} s: physics only, MPC, PID) ...")
    rtf = realtime_factors(cfg, model, params)
    rtf_physics, rtf_mpc, rtf_pid = rtf["physics_only"], rtf["mpc"], rtf["pid"]

    log(
        "bench: physics speed, physics vs kinematics at rest"
        + (", render speed" if render else "")
        + " ..."
    )
    physics = physics_speed()
    physics["tip_vs_kinematics_max_m"] = kinematics_agreement()
    rendering = render_fps() if render else {"fps": None, "skipped": "--no-render"}

    fastest = min(mpc_us, key=lambda b: mpc_us[b]["median"])
    main = default_backend if default_backend in mpc_us else fastest
    speedup = {b: naive["median"] / v["median"] for b, v in mpc_us.items()}
    result: dict[str, Any] = {
        "mpc_step_us": mpc_us,
        "naive_step_us": {k: naive[k] for k in ("median", "p99", "max")},
        "realtime_factor": {
            "physics_only": rtf_physics["factor"],
            "mpc": rtf_mpc["factor"],
            "pid": rtf_pid["factor"],
        },
        "render_fps": rendering["fps"],
        "machine": machine_description(),
        "default_backend": main,
        "fastest_backend": fastest,
        "speedup_vs_naive": speedup,
        "mpc_details": details,
        "mpc_step_us_qp_heavy": heavy_us,
        "naive_details": {**naive, "solver": f"qpsolvers:{naive_solver}"},
        "realtime_details": {
            "physics_only": rtf_physics,
            "mpc": rtf_mpc,
            "pid": rtf_pid,
            # the fastest rounds' ratios, in wall time and in this process's CPU time (what
            # other processes on a shared machine do to the wall clock drops out)
            "mpc_vs_physics_only": rtf_mpc["vs_physics_only"],
            "pid_vs_physics_only": rtf_pid["vs_physics_only"],
            "mpc_vs_physics_only_cpu": rtf_mpc["vs_physics_only_cpu"],
            "pid_vs_physics_only_cpu": rtf_pid["vs_physics_only_cpu"],
            # medians of the ratios within each round (the runs of a round share the load)
            "mpc_vs_physics_only_cpu_paired_median": rtf_mpc["vs_physics_only_cpu_paired_median"],
            "pid_vs_physics_only_cpu_paired_median": rtf_pid["vs_physics_only_cpu_paired_median"],
        },
        "skipped_backends": skipped,
        "physics": physics,
        "render": rendering,
        "settings": {
            **dataclasses.asdict(params),
            "backends": backends,
            "reference": "paper sines (SPEC §6), start offset from the reference",
            "du_max_rad": params.max_motor_speed_rad_s * params.ts_s,
        },
    }
    result["targets"] = targets(result)
    return result
