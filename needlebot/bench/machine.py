"""What the machine does without a controller: its description, the physics' speed, the
physics tip against the kinematics, the render speed and the command line's start time."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.plant import Plant

#: Runs of ``needlebot --help`` whose median is ``cli_start_s``.
CLI_START_RUNS = 10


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


def cli_start(runs: int = CLI_START_RUNS) -> dict[str, Any]:
    """Wall and CPU time (s) of ``needlebot --help`` as a new process (``sys.executable -m
    needlebot --help``): {"median_s", "min_s", "max_s", "cpu_median_s", "runs"}. The CPU time
    (user + system of the child) shows the start's own cost where other processes share the
    machine and stretch the wall time."""
    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    walls, cpus = [], []
    for _ in range(runs):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "needlebot", "--help"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            check=True,
        )
        walls.append(time.perf_counter() - t0)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))
    return {
        "median_s": statistics.median(walls),
        "min_s": min(walls),
        "max_s": max(walls),
        "cpu_median_s": statistics.median(cpus),
        "runs": runs,
    }
