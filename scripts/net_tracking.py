"""Track the paper's sines over real UDP sockets: a robot process and a controller process on
the loopback, the link impaired on the wire, the robot's clock offset and drifting on purpose;
a few runs per clock setting. Prints, per run, the y_a error std (cm) on the machine's shared
clock (the robot's samples against the reference) and on the controller's clock estimate, the
estimated against the injected offset and drift, and the robot's step lateness; then the mean
per setting and its ratio to the synchronised runs' mean.

    python scripts/net_tracking.py [--runs 5] [--link jittery-250] [--asymmetry-ms 199.5]
        [--clock 0,0 --clock 50,100 --clock -50,100] [--json]

``--clock OFFSET_MS,DRIFT_PPM`` may be repeated (default: synchronised, +50 ms and -50 ms, both
at 100 ppm). The asymmetry (the uplink's minimum one-way delay minus the downlink's) is stated to
the controller, as docs/net.md explains; without it the clock estimate is off by half of it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from needlebot.net.run import spawn_robot, stop_robot
from needlebot.net.tracking import true_tracking_cm

#: Wall time a robot process may live (s): a 10.5 s tracking run with its warm-up and margin.
ROBOT_LIFETIME_S = 60.0


def one_run(
    link: str, offset_ms: float, drift_ppm: float, asymmetry_ms: float, folder: Path, tag: str
) -> dict:
    """One robot + controller run; its figures."""
    robot_log, ctrl_log = folder / f"robot_{tag}.npz", folder / f"controller_{tag}.npz"
    extra = ["--link", link, "--clock-offset-ms", f"{offset_ms:g}",
             "--clock-drift-ppm", f"{drift_ppm:g}", "--log", str(robot_log)]  # fmt: skip
    proc, (host, port) = spawn_robot(extra, ROBOT_LIFETIME_S)
    try:
        cmd = [sys.executable, "-m", "needlebot", "controller", "--robot", f"{host}:{port}",
               "--controller", "mpc", "--sines", "--link", link, "--clock-asymmetry-ms",
               f"{asymmetry_ms:g}", "--log", str(ctrl_log), "--json"]  # fmt: skip
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    finally:
        robot = stop_robot(proc)
    if done.returncode != 0:
        raise SystemExit(f"controller failed ({done.returncode}): {done.stderr.strip()[-400:]}")
    ctrl = json.loads(done.stdout.strip().splitlines()[-1])
    with np.load(ctrl_log) as c, np.load(robot_log) as r:
        shared = true_tracking_cm(dict(c), dict(r))
    return {
        "offset_ms": offset_ms,
        "drift_ppm": drift_ppm,
        "ya_std_shared_clock_cm": shared,
        "ya_std_controller_clock_cm": ctrl.get("ya_error_std_cm"),
        "clock_offset_estimate_ms": ctrl.get("clock_offset_estimate_ms"),
        "clock_drift_estimate_ppm": ctrl.get("clock_drift_estimate_ppm"),
        "delay_estimate_ms": ctrl.get("delay_estimate_ms"),
        "late_steps_fraction": robot.get("late_steps_fraction"),
        "lateness_median_ms": robot.get("lateness_median_ms"),
        "lateness_p99_ms": robot.get("lateness_p99_ms"),
        "lateness_max_ms": robot.get("lateness_max_ms"),
        "scheduler": robot.get("scheduler"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--link", default="jittery-250")
    ap.add_argument("--asymmetry-ms", type=float, default=199.5)
    ap.add_argument("--clock", action="append", default=None, help="OFFSET_MS,DRIFT_PPM")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    clocks = [
        tuple(float(v) for v in c.split(",")) for c in (args.clock or ["0,0", "50,100", "-50,100"])
    ]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for offset, drift in clocks:
            for i in range(args.runs):
                row = one_run(args.link, offset, drift, args.asymmetry_ms, Path(tmp), f"{i}")
                rows.append(row)
                if not args.json:
                    print(
                        f"clock {offset:+g} ms {drift:g} ppm run {i}: y_a std "
                        f"{row['ya_std_shared_clock_cm']:.4f} cm (shared clock), "
                        f"{row['ya_std_controller_clock_cm']:.4f} (controller's); offset est "
                        f"{row['clock_offset_estimate_ms']:.2f} ms, drift est "
                        f"{row['clock_drift_estimate_ppm']:.1f} ppm; late steps "
                        f"{100 * row['late_steps_fraction']:.2f} %, lateness median "
                        f"{row['lateness_median_ms']:.3f} p99 {row['lateness_p99_ms']:.3f} max "
                        f"{row['lateness_max_ms']:.2f} ms",
                        flush=True,
                    )
    means = {}
    for offset, drift in clocks:
        vals = [
            r["ya_std_shared_clock_cm"]
            for r in rows
            if (r["offset_ms"], r["drift_ppm"]) == (offset, drift)
        ]
        means[(offset, drift)] = float(np.mean(vals))
    base = means.get((0.0, 0.0))
    summary = [
        {
            "offset_ms": o,
            "drift_ppm": d,
            "mean_cm": m,
            "ratio_to_synchronised": None if base is None else m / base,
        }
        for (o, d), m in means.items()
    ]
    if args.json:
        print(json.dumps({"runs": rows, "summary": summary}))
    else:
        for s in summary:
            ratio = (
                ""
                if s["ratio_to_synchronised"] is None
                else f", {s['ratio_to_synchronised']:.2f} x synchronised"
            )
            setting = f"clock {s['offset_ms']:+g} ms {s['drift_ppm']:g} ppm"
            print(f"{setting}: mean {s['mean_cm']:.4f} cm{ratio}")


if __name__ == "__main__":
    main()
