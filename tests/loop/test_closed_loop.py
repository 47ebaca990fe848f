"""Closed loops on the MuJoCo physics: PID and MPC reach tip targets across the workspace (MPC
also through 250 ms of delay), the command is applied exactly the delay after it is sent, the MPC
never violates its Δu and u bounds, and a plug-in controller found by entry point runs."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from needlebot.controllers import registry
from needlebot.controllers.mpc.settings import motor_speed_bound_rad_s
from needlebot.experiment.assemble import make_context, make_plant, run_case
from needlebot.experiment.modelstore import CACHE_ENV, cache_dir, identification_key, identify
from needlebot.experiment.spec import Case, ControllerSpec, ExperimentConfig, ReferenceSpec
from needlebot.kinematics import Geometry
from needlebot.link import ChannelParams, LinkParams
from needlebot.loop import LoopParams, run_loop
from needlebot.loop.reference import hold
from needlebot.plant import SensorParams

PLUGIN_DIR = Path(__file__).parents[1] / "plugin_example"
PLUGIN_NAME = "nb-integral"
TOLERANCE_M = 0.05e-3  # the tip band every reach must end in
SETTLED_WINDOW_S = 0.2  # the tip must stay in the band over the run's last 0.2 s
FLOAT_TOL_RAD = 1e-9  # round-off allowed on a bound (rad)


def workspace_targets_mm(n: int, seed: int) -> list[tuple[float, float, float]]:
    """``n`` tip targets (mm) spread over the workspace: the tips of random admissible q."""
    g = Geometry()
    q = np.random.default_rng(seed).uniform(-0.95, 0.95, (n, 4)) * g.q_max
    return [tuple(float(v) for v in g.forward(qi) * 1e3) for qi in q]


def reach_config(
    label: str, duration_s: float, targets_mm, settings: dict | None = None
) -> ExperimentConfig:
    """The configuration ``needlebot reach`` builds (noise-free encoders, start at home)."""
    return ExperimentConfig(
        name="reach",
        controllers=(ControllerSpec(label=label, settings=settings or {}),),
        sensors=SensorParams(encoder_noise_m=0.0),
        loop=LoopParams(duration_s=duration_s),
        reference=ReferenceSpec(kind="tip-steps", targets_mm=tuple(targets_mm)),
    )


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    """The identified plant model, identified once per test session into a temporary cache
    (the one ``needlebot reach`` uses, so the CLI tests reuse it)."""
    mp = pytest.MonkeyPatch()
    mp.setenv(CACHE_ENV, str(tmp_path_factory.getbasetemp() / "needlebot-cache"))
    cfg = dataclasses.replace(reach_config("mpc", 1.0, [(0.0, 0.0, -50.0)]), seed=0)
    m, _, _ = identify(cfg, cache_dir(identification_key(cfg)), log=lambda msg: None)
    yield m
    mp.undo()


def reach_errors_m(log, target_mm) -> tuple[float, float]:
    """(final tip error, worst tip error over the last SETTLED_WINDOW_S) in m."""
    err = np.linalg.norm(log.tip_m - np.asarray(target_mm) * 1e-3, axis=1)
    last = log.t_s >= log.t_s[-1] - SETTLED_WINDOW_S
    return float(err[-1]), float(err[last].max())


def assert_reaches(cfg, label, delay_ms, targets, model):
    worst = 0.0
    for target in targets:
        summary, log = run_case(cfg, Case(label, delay_ms, target), model)
        assert summary["error"] is None
        assert summary["move_mm"] > 3.0  # a real move from home, not a target already reached
        final, window = reach_errors_m(log, target)
        assert window < TOLERANCE_M, (
            f"{label} at {delay_ms} ms: tip {window * 1e3:.4f} mm from {target} in the last "
            f"{SETTLED_WINDOW_S} s"
        )
        worst = max(worst, window)
    return worst


@pytest.mark.parametrize("label", ["pid", "mpc"])
def test_reaches_targets_across_the_workspace_without_delay(label, model):
    targets = workspace_targets_mm(7, seed=11)
    assert_reaches(reach_config(label, 1.5, targets), label, 0.0, targets, model)


def test_mpc_reaches_targets_through_250_ms_of_delay(model):
    targets = workspace_targets_mm(6, seed=12)
    cfg = reach_config("mpc", 2.0, targets)
    assert_reaches(cfg, "mpc", 250.0, targets, model)
    # the delay is real: nothing moves before the first command arrives
    _, log = run_case(cfg, Case("mpc", 250.0, targets[0]), model)
    early = log.t_s < 0.25 - 1e-9
    assert np.abs(log.tip_m[early] - log.tip_m[0]).max() < 1e-6
    assert np.abs(log.tip_m[-1] - log.tip_m[0]).max() > 3e-3


@pytest.mark.parametrize(
    "delay_ms,jitter_ms,loss,seed",
    [(300.0, 60.0, 0.05, 15), (250.0, 50.0, 0.01, 16), (150.0, 30.0, 0.05, 17)],
)
def test_mpc_reaches_over_jittery_lossy_links_with_the_tissue_force(
    delay_ms, jitter_ms, loss, seed, model
):
    """The default MPC, not told the delay, over a jittery lossy link, the drive limits and the
    tissue force on (the defaults)."""
    targets = workspace_targets_mm(2, seed=seed)
    up = ChannelParams(delay_ms=delay_ms, jitter="uniform", jitter_ms=jitter_ms, loss=loss)
    cfg = reach_config("mpc", 2.5, targets)
    cfg = dataclasses.replace(cfg, loop=LoopParams(duration_s=2.5, link=LinkParams(uplink=up)))
    assert cfg.plant.drive_limits and cfg.plant.tissue.axial_peak_n > 0
    assert cfg.plant.tissue.start_s + cfg.plant.tissue.rise_s < 2.5  # the force acts in the run
    assert_reaches(cfg, "mpc", 0.0, targets, model)
    _, log = run_case(cfg, Case("mpc", 0.0, targets[0]), model)
    assert log.stats["delay_model_ms"] >= delay_ms  # learned: at least the base delay


@pytest.mark.parametrize("delay_ms", [120, 37])
def test_applied_command_is_the_sent_command_shifted_by_the_delay(delay_ms, model):
    target = workspace_targets_mm(1, seed=13)[0]
    cfg = reach_config("mpc", 1.0, [target])
    _, log = run_case(cfg, Case("mpc", float(delay_ms), target), model)
    sent = log.command_sent_rad
    assert len(np.unique(sent[:, 0])) > 20  # the controller really moves the command
    sps = int(round(cfg.loop.ts_s / log.physics_dt_s))
    # every command sent at physics step k * sps comes into force at k * sps + delay, in order
    changes = log.applied_change_step[1:]  # entry 0: the hold command in force from the start
    n_due = np.count_nonzero(np.arange(len(sent)) * sps + delay_ms <= (len(sent) - 1) * sps)
    assert len(changes) == n_due
    np.testing.assert_array_equal(changes, np.arange(n_due) * sps + delay_ms)
    np.testing.assert_array_equal(log.applied_change_value_rad[1:], sent[:n_due])
    # at control instant k the drivers hold the command sent ceil(delay / Ts) periods before
    lag = -(-delay_ms // sps)
    u0 = log.applied_change_value_rad[0]
    np.testing.assert_array_equal(log.command_applied_rad[lag:], sent[: len(sent) - lag])
    np.testing.assert_array_equal(log.command_applied_rad[:lag], np.tile(u0, (lag, 1)))


def _bounds_check(cfg, log, speed_rad_s):
    """(max |Δu| / bound, max excess over u limits) after asserting neither is violated."""
    plant = make_plant(cfg)
    u_min, u_max = plant.u_limits_rad()
    u0 = log.applied_change_value_rad[0]
    du = np.diff(np.vstack([u0, log.command_sent_rad]), axis=0)
    du_bound = speed_rad_s * cfg.loop.ts_s
    assert np.abs(du).max() <= du_bound + FLOAT_TOL_RAD
    assert np.all(log.command_sent_rad <= u_max + FLOAT_TOL_RAD)
    assert np.all(log.command_sent_rad >= u_min - FLOAT_TOL_RAD)
    return np.abs(du).max() / du_bound


@pytest.mark.parametrize(
    "speed_rad_s,duration_s",
    [
        (100.0 * np.pi, 1.0),  # the default speed limit, active on the first moves of a big step
        (30.0, 2.5),  # a slow motor: the blocks crawl at 9.5 mm/s, bound active for most moves
    ],
)
def test_mpc_du_bounds_hold_on_physics(speed_rad_s, duration_s, model):
    g = Geometry()
    # the biggest step there is: both blocks across their whole travel
    q_far = np.array([-0.95, 0.95, 0.95, -0.95]) * g.q_max
    target = tuple(float(v) for v in g.forward(q_far) * 1e3)
    cfg = reach_config("mpc", duration_s, [target], {"max_motor_speed_rad_s": speed_rad_s})
    summary, log = run_case(cfg, Case("mpc", 0.0, target), model)
    assert summary["error"] is None
    ratio = _bounds_check(cfg, log, speed_rad_s)
    assert ratio > 1 - 1e-6  # the bound is reached, so the check above is not vacuous
    assert log.stats["constrained_steps"] > 0 and log.stats["fallbacks"] == 0
    if speed_rad_s < 50:
        # limited motor speed: the blocks need about travel / (speed * m_per_rad) to get there
        plant = make_plant(cfg)
        dq_max = np.abs(log.reference_m[0] - log.blocks_m[0]).max()
        min_time_s = dq_max / (speed_rad_s * plant.m_per_rad)
        assert summary["settle_time_s"] >= 0.9 * min_time_s
    final, _ = reach_errors_m(log, target)
    assert final < TOLERANCE_M


def test_mpc_u_bounds_hold_against_a_reference_beyond_travel(model):
    """A reference outside the travel (bypassing the planner) pins the commands on u_max."""
    cfg = reach_config("mpc", 1.0, [(0.0, 0.0, -50.0)])
    plant = make_plant(cfg)
    ctx = make_context(cfg, plant, model, 0.0)
    ctrl = registry.create("mpc", ctx)
    beyond = np.array([1.2, -1.2, 1.2, -1.2]) * cfg.geometry.q_max
    log = run_loop(plant, ctrl, hold(beyond, 101), LoopParams(duration_s=1.0), q0_m=np.zeros(4))
    _bounds_check(cfg, log, motor_speed_bound_rad_s(ctx, ctrl.settings))
    u_min, u_max = plant.u_limits_rad()
    limit = np.where(beyond > 0, u_max, u_min)
    # the commands end on the limit, and the blocks at the end of their travel
    np.testing.assert_allclose(log.command_sent_rad[-1], limit, rtol=0, atol=FLOAT_TOL_RAD)
    np.testing.assert_allclose(np.abs(log.blocks_m[-1]), cfg.geometry.q_max, atol=0.05e-3)
    assert ctrl.stats()["fallbacks"] == 0


@pytest.fixture()
def plugin(monkeypatch):
    """The test package ``tests/plugin_example`` on sys.path: its dist-info declares the
    ``needlebot.controllers`` entry point ``nb-integral``."""
    monkeypatch.syspath_prepend(str(PLUGIN_DIR))
    yield PLUGIN_NAME
    monkeypatch.delitem(sys.modules, "nb_integral_plugin", raising=False)


def test_entry_point_plugin_runs_in_the_physics_loop(plugin):
    assert plugin in registry.available()
    assert plugin not in registry._REGISTRY  # found through the entry point, not registered
    cfg = reach_config(plugin, 1.5, workspace_targets_mm(3, seed=14))
    for target in cfg.reference.targets_mm:
        plant = make_plant(cfg)
        ctrl = registry.create(plugin, make_context(cfg, plant, None, 0.0), gain=0.3)
        assert type(ctrl).__module__ == "nb_integral_plugin"
        q = cfg.geometry.inverse(np.asarray(target) * 1e-3)
        log = run_loop(plant, ctrl, hold(q, 151), LoopParams(duration_s=1.5), q0_m=np.zeros(4))
        final, window = reach_errors_m(log, target)
        assert window < TOLERANCE_M
        assert log.controller == "nb-integral" and log.stats == {"steps": 151.0}
    with pytest.raises(ValueError, match="gain"):
        registry.create(plugin, make_context(cfg, make_plant(cfg), None, 0.0), gain=2.0)


def test_entry_point_plugin_runs_through_reach(plugin, model, capsys):
    import json

    from needlebot.cli import main

    target = workspace_targets_mm(1, seed=15)[0]
    tip = ",".join(f"{v:.4f}" for v in target)
    rc = main(["reach", f"--tip-mm={tip}", f"--controller={plugin}", "--duration-s=1.5", "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    result = json.loads(out.out)
    assert result["controller"] == plugin
    assert result["error_m"] < TOLERANCE_M
    assert result["controller_stats"] == {"steps": 151.0}
