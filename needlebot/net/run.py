"""A controller session over UDP from an experiment case, its figures, and a robot process
started on the loopback for it (``needlebot controller``, ``needlebot reach --transport udp``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.core.errors import RunError
from needlebot.experiment.spec import Case, ExperimentConfig
from needlebot.identification.arx import PlantModel
from needlebot.link import ChannelParams
from needlebot.loop.metrics import settling_time_s
from needlebot.net.controller import ControllerParams, NetController
from needlebot.net.session import session_parts
from needlebot.net.tracking import tracking_figures


def run_session(
    cfg: ExperimentConfig,
    case: Case,
    model: PlantModel | None,
    robot: tuple[str, int],
    uplink: ChannelParams,
    emergency_at_s: float | None = None,
    log_path: Path | None = None,
    on_start: Callable[[], None] | None = None,
    clock_asymmetry_ms: float = 0.0,
    realtime: bool = True,
) -> dict[str, Any]:
    """Run ``case`` of ``cfg`` against the robot at ``robot``; the figures (``docs/net.md``):
    the reach's target, tip and error (the physics tip the robot reported last), settling time,
    the clock estimate, the packets, the robot's lateness share and, for a tracking reference,
    the y_a error std as the controller's clock puts the robot's samples."""
    parts = session_parts(cfg, case, model)
    loop = parts.loop
    params = ControllerParams(
        robot=robot,
        ts_s=loop.ts_s,
        duration_s=loop.duration_s,
        lead_in_s=loop.lead_in_s,
        uplink=uplink,
        seed=loop.seed,
        emergency_at_s=emergency_at_s,
        live_reference=loop.live_reference,
        clock_asymmetry_ms=clock_asymmetry_ms,
        realtime=realtime,
    )
    net = NetController(parts.controller, parts.reference_m, params, parts.m_per_rad, parts.q0_m)
    out = net.run(on_start)
    rec = net.record
    if log_path is not None:
        rec.save(log_path, 1e-3, case.label, net.origin, net.images.array())
        out["log"] = str(log_path)
    rx = rec.rx_array()
    tip = rec.last.tip_m if rec.last is not None else np.full(3, np.nan)
    out["tip_m"] = tip.tolist()
    out["controller"] = case.label
    out["clock_asymmetry_ms"] = clock_asymmetry_ms
    out["duration_s"] = loop.duration_s
    stats = parts.controller.stats()
    out["delay_estimate_ms"] = stats.get("delay_model_ms")
    out["controller_stats"] = {k: v for k, v in stats.items() if not k.startswith("link_")}
    if parts.tip_target_m is not None:
        target = parts.tip_target_m
        out["target_m"] = target.tolist()
        out["error_m"] = float(np.linalg.norm(tip - target))
        keep = rx[:, 0] >= 0.0
        order = np.argsort(rx[keep, 0])
        t, tips = rx[keep, 0][order], rx[keep, 6:9][order]
        settle = (
            settling_time_s(t, np.linalg.norm(tips - target, axis=1), cfg.settle_tolerance_m)
            if len(t)
            else float("nan")
        )
        out["settle_time_s"] = None if np.isnan(settle) else settle
    else:
        out.update(tracking_figures(rec.t_s[: rec.filled], rec.reference_m[: rec.filled], rx))
    return out


def spawn_robot(extra: list[str], duration_s: float) -> tuple[subprocess.Popen, tuple[str, int]]:
    """Start ``needlebot robot --listen 127.0.0.1:0 --json`` (plus ``extra``) for at most
    ``duration_s``; the process and the address it bound (read from its first line)."""
    cmd = [sys.executable, "-m", "needlebot", "robot", "--listen", "127.0.0.1:0", "--json"]
    cmd += ["--duration-s", f"{duration_s:g}", *extra]
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])  # this needlebot, whatever the cwd
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if not line.startswith("listening "):
        proc.kill()
        err = proc.stderr.read() if proc.stderr is not None else ""
        raise RunError(f"the robot process did not start: {(line + err).strip()[-300:]}")
    host, port = line.split()[1].rsplit(":", 1)
    return proc, (host, int(port))


def stop_robot(proc: subprocess.Popen, timeout_s: float = 10.0) -> dict[str, Any]:
    """SIGTERM to a robot started by :func:`spawn_robot`; its JSON summary."""
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, stderr = proc.communicate()
    for line in reversed(stdout.strip().splitlines()):
        if line.startswith("{"):
            return dict(json.loads(line))
    raise RunError(f"the robot process gave no summary: {stderr.strip()[-300:]}")
