"""The targets and the printed table of ``needlebot bench``, from the result of
:func:`needlebot.bench.suite.run_bench`."""

from __future__ import annotations

from typing import Any

#: The performance targets.
TARGET_MEDIAN_US = 200.0
TARGET_P99_US = 2000.0
TARGET_SPEEDUP = 20.0
TARGET_REALTIME_FACTOR = 50.0
#: The MPC closed loop's real-time factor relative to the physics alone.
TARGET_MPC_VS_PHYSICS = 0.7
#: Frames per second of the default look at 640 x 480.
TARGET_RENDER_FPS = 60.0
#: Wall time of ``needlebot --help`` as a new process (s, median).
TARGET_CLI_START_S = 0.3


def targets(result: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The targets, each {"met", "value", "target"}, for the default back end."""
    b = result["default_backend"]
    m = result["mpc_step_us"][b]
    speedup = result["speedup_vs_naive"][b]
    rtf = result["realtime_factor"]["mpc"]
    # judged on CPU time of the fastest rounds: on a shared machine the wall clock, and every
    # slower round, measures the neighbours
    ratio = result["realtime_details"]["mpc_vs_physics_only_cpu"]
    fps = result["render_fps"]
    return {
        "median_us": {
            "met": m["median"] <= TARGET_MEDIAN_US,
            "value": m["median"],
            "target": f"<= {TARGET_MEDIAN_US:g}",
        },
        "p99_us": {
            "met": m["p99"] <= TARGET_P99_US,
            "value": m["p99"],
            "target": f"<= {TARGET_P99_US:g}",
        },
        "speedup_vs_naive": {
            "met": speedup >= TARGET_SPEEDUP,
            "value": speedup,
            "target": f">= {TARGET_SPEEDUP:g}",
        },
        "realtime_factor_mpc": {
            "met": rtf >= TARGET_REALTIME_FACTOR,
            "value": rtf,
            "target": f">= {TARGET_REALTIME_FACTOR:g}",
        },
        "mpc_vs_physics_only_cpu": {
            "met": ratio >= TARGET_MPC_VS_PHYSICS,
            "value": ratio,
            "target": f">= {TARGET_MPC_VS_PHYSICS:g}",
        },
        "render_fps": {
            "met": fps is not None and fps >= TARGET_RENDER_FPS,
            "value": fps,
            "target": f">= {TARGET_RENDER_FPS:g}",
        },
        "cli_start_s": {
            "met": result["cli_start_s"] < TARGET_CLI_START_S,
            "value": result["cli_start_s"],
            "target": f"< {TARGET_CLI_START_S:g}",
        },
    }


def format_report(result: dict[str, Any]) -> str:
    """The human-readable table of :func:`run_bench`'s result."""
    s = result["settings"]
    lines = [
        f"MPC step time, Np = {s['np_steps']}, Nc = {s['nc_steps']}, Ts = {s['ts_s']:g} s, "
        f"paper sines on the MuJoCo plant, |du| <= {s['du_max_rad']:.4g} rad",
        f"{'back end':<20} {'median us':>10} {'p99 us':>10} {'max us':>10} {'steps':>6} "
        f"{'bound %':>8} {'x naive':>8}",
    ]
    for b, v in result["mpc_step_us"].items():
        d = result["mpc_details"][b]
        lines.append(
            f"{b:<20} {v['median']:>10.1f} {v['p99']:>10.1f} {v['max']:>10.1f} {d['steps']:>6d} "
            f"{100 * d['constrained_fraction']:>7.1f}% {result['speedup_vs_naive'][b]:>8.1f}"
        )
    n = result["naive_step_us"]
    nd = result["naive_details"]
    lines.append(
        f"{'naive (' + nd['solver'] + ')':<20} {n['median']:>10.1f} {n['p99']:>10.1f} "
        f"{n['max']:>10.1f} {nd['steps']:>6d} {'':>8} {1.0:>8.1f}"
    )
    b = result["default_backend"]
    lines.append(
        f"bound %: steps whose planned moves hit a Δu or travel bound (a QP was solved); the "
        f"applied move was at the Δu bound in "
        f"{100 * result['mpc_details'][b]['first_move_at_du_bound_fraction']:.1f}% of steps"
    )
    heavy = result.get("mpc_step_us_qp_heavy") or {}
    if heavy:
        lines.append(
            f"QP-heavy run (|du| <= {s['qp_heavy_max_motor_speed_rad_s'] * s['ts_s']:.4g} rad):"
        )
        for bk, v in heavy.items():
            lines.append(
                f"{bk:<20} {v['median']:>10.1f} {v['p99']:>10.1f} {v['max']:>10.1f} "
                f"{'':>6} {100 * v['constrained_fraction']:>7.1f}%"
            )
    for backend, why in result["skipped_backends"].items():
        lines.append(f"skipped {backend}: {why}")
    rt = result["realtime_details"]
    lines.append(
        f"real time factors, no rendering: physics only {rt['physics_only']['factor']:.1f}x, "
        f"MPC ({b}) {rt['mpc']['factor']:.1f}x ({rt['mpc_vs_physics_only']:.2f} of the physics), "
        f"PID {rt['pid']['factor']:.1f}x ({rt['pid_vs_physics_only']:.2f}) (fastest of "
        f"{len(rt['mpc']['factors'])} rounds of {rt['mpc']['simulated_s']:g} s simulated"
        f"{_pinned(rt['physics_only'].get('pinned_cpu'))}); from "
        f"CPU time: physics only {rt['physics_only']['cpu_factor']:.1f}x, MPC "
        f"{rt['mpc']['cpu_factor']:.1f}x ({rt['mpc_vs_physics_only_cpu']:.2f}), PID "
        f"{rt['pid']['cpu_factor']:.1f}x ({rt['pid_vs_physics_only_cpu']:.2f}); median of the "
        f"ratios per round, CPU time: MPC {rt['mpc_vs_physics_only_cpu_paired_median']:.2f}, "
        f"PID {rt['pid_vs_physics_only_cpu_paired_median']:.2f}"
    )
    ph = result["physics"]
    lines.append(
        f"physics: {ph['steps_per_s'] / 1e3:.0f} k steps/s (mj_step nstep=1000), "
        f"{ph['steps_per_s_single'] / 1e3:.0f} k steps/s one at a time "
        f"(step {ph['timestep_s'] * 1e3:g} ms); tip site vs forward kinematics at rest: "
        f"max {ph['tip_vs_kinematics_max_m'] * 1e9:.1f} nm"
    )
    rd = result["render"]
    if rd["fps"] is None:
        lines.append(f"render: not measured ({rd['skipped']})")
    else:
        lines.append(
            f"render {rd['width']}x{rd['height']}, default look, camera {rd['camera']!r}, one "
            f"renderer ({rd['backend']}): {rd['fps']:.1f} fps (median frame; "
            f"{rd['fps_mean']:.1f} over all {rd['frames']} frames, {rd['fps_cpu']:.1f} per CPU s)"
        )
    cs = result["cli_start"]
    lines.append(
        f"command line start (needlebot --help as a new process, {cs['runs']} runs): median "
        f"{cs['median_s']:.3f} s wall (min {cs['min_s']:.3f}, max {cs['max_s']:.3f}), "
        f"{cs['cpu_median_s']:.3f} s CPU"
    )
    lines.append(f"targets ({b}):")
    for name, t in result["targets"].items():
        value = "n/a" if t["value"] is None else f"{t['value']:10.2f}"
        lines.append(
            f"  {'met   ' if t['met'] else 'MISSED'} {name:<20} {value:>10} (target {t['target']})"
        )
    lines.append(f"machine: {result['machine']}")
    return "\n".join(lines)


def _pinned(cpu: int | None) -> str:
    return f", pinned to CPU {cpu}" if cpu is not None else ", not pinned to a CPU"
