"""The experiment schema's robustness keys: seeds, link scenarios, plant mismatch, delay_known,
live_reference; bad values refused at load with the key and its line, nothing written."""

import textwrap

import numpy as np
import pytest

from needlebot.core.config import ConfigError
from needlebot.core.errors import UserError
from needlebot.experiment.assemble import (
    case_setup,
    make_context,
    make_plant,
)
from needlebot.experiment.caseloop import case_loop
from needlebot.experiment.run import run_experiment
from needlebot.experiment.spec import cases, load_experiment
from needlebot.link import preset
from needlebot.loop import LoopParams

BASE = textwrap.dedent(
    """
    name = "robust"
    seed = 1
    seeds = [3, 4, 5]
    delays_ms = [50]
    jobs = 1

    [plant]
    drive_limits = true

    [loop]
    duration_s = 0.8
    lead_in_s = 0.1

    [reference]
    kind = "paper-sines"
    hold_s = 0.2

    [mismatch]
    parameters = ["screw_friction_n", "servo_kp_n_m_per_rad", "drive.backlash_m"]
    spread = 0.3

    [[scenarios]]
    name = "jitter"
    preset = "jittery-250"
    uplink = { loss = 0.02 }

    [[scenarios]]
    name = "drift"
    preset = "drift-100-300"

    [[controllers]]
    label = "pid-paper"
    delay_known = true

    [[controllers]]
    label = "mpc-live"
    name = "mpc"
    scenarios = ["jitter"]
    delays_ms = []
    live_reference = true

    [[controllers]]
    label = "open-loop"
    delays_ms = [0]
    scenarios = []

    [video]
    enabled = false
    """
)


def write(tmp_path, text=BASE, name="robust.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_cases_are_controller_by_delay_or_scenario_by_seed(tmp_path):
    cfg = load_experiment(write(tmp_path))
    keys = [c.key for c in cases(cfg)]
    assert keys == [
        *(f"pid-paper_50ms_seed{s}" for s in (3, 4, 5)),
        *(f"pid-paper_jitter_seed{s}" for s in (3, 4, 5)),
        *(f"pid-paper_drift_seed{s}" for s in (3, 4, 5)),
        *(f"mpc-live_jitter_seed{s}" for s in (3, 4, 5)),
        *(f"open-loop_0ms_seed{s}" for s in (3, 4, 5)),
    ]
    jitter = [c for c in cases(cfg) if c.scenario == "jitter"][0]
    assert jitter.delay_ms == 250.0  # the scenario's nominal uplink delay


def test_scenario_overrides_apply_on_top_of_the_preset(tmp_path):
    cfg = load_experiment(write(tmp_path))
    link = cfg.scenario("jitter").link()
    want = preset("jittery-250")
    assert link.uplink.loss == 0.02
    assert (link.uplink.delay_ms, link.uplink.jitter_ms) == (want.uplink.delay_ms, 50.0)
    assert link.downlink == want.downlink
    assert cfg.scenario("drift").link() == preset("drift-100-300")


def test_mismatch_is_drawn_per_seed_within_the_spread_and_the_same_for_every_controller(tmp_path):
    cfg = load_experiment(write(tmp_path))
    setups = [case_setup(cfg, c) for c in cases(cfg)]
    by_seed: dict[int, dict] = {}
    for s in setups:
        assert s.seed == s.case.seed
        by_seed.setdefault(s.seed, s.mismatch)
        assert s.mismatch == by_seed[s.seed]  # paired across controllers and scenarios
        for name, f in s.mismatch.items():
            assert 0.7 <= f <= 1.3, (name, f)
        assert s.plant.screw_friction_n == pytest.approx(
            cfg.plant.screw_friction_n * s.mismatch["screw_friction_n"]
        )
        assert s.plant.drive.backlash_m == pytest.approx(
            cfg.plant.drive.backlash_m * s.mismatch["drive.backlash_m"]
        )
    factors = np.array([[m[k] for k in sorted(m)] for m in by_seed.values()])
    assert len({tuple(row) for row in factors}) == 3  # each seed its own plant
    assert cfg.plant.screw_friction_n == 3.0  # the nominal plant (identification) untouched


def test_the_delay_is_given_only_to_a_controller_that_declares_it_known(tmp_path):
    cfg = load_experiment(write(tmp_path))
    known = case_setup(cfg, cases(cfg)[0])
    unknown = case_setup(cfg, [c for c in cases(cfg) if c.label == "mpc-live"][0])
    assert known.known_delay_ms == 50.0 and unknown.known_delay_ms is None
    plant = make_plant(known)
    assert make_context(known, plant, None, known.known_delay_ms).delay_s == pytest.approx(0.05)
    assert make_context(unknown, plant, None, unknown.known_delay_ms).delay_s is None


def test_a_case_loop_carries_its_link_and_live_reference():
    link = preset("jittery-250")
    p = case_loop(LoopParams(), 250.0, 7, 0.5, link, True)
    assert (p.link, p.live_reference, p.command_delay_ms, p.seed) == (link, True, 0.0, 7)
    assert case_loop(LoopParams(), 50.0, 7).link is None
    assert case_loop(LoopParams(), 50.0, 7).command_delay_ms == 50.0


@pytest.mark.parametrize(
    "old,new,key,words",
    [
        ('preset = "jittery-250"', 'preset = "wifi"', "preset", ["'wifi'", "jittery-250"]),
        ("uplink = { loss = 0.02 }", "uplink = { los = 0.02 }", "uplink", ["los"]),
        ("uplink = { loss = 0.02 }", "uplink = { loss = 2.0 }", "uplink", ["loss"]),
        ('name = "drift"', 'name = "jitter"', 'name = "jitter"', ["unique"]),
        ("seeds = [3, 4, 5]", "seeds = [3, 3]", "seeds", ["repeats 3"]),
        ("seeds = [3, 4, 5]", "seeds = [-1]", "seeds", ["-1"]),
        ('"screw_friction_n",', '"screw_frict",', "parameters", ["screw_frict"]),
        ('"screw_friction_n",', '"timestep_s",', "parameters", ["timestep_s"]),
        ("spread = 0.3", "spread = 0.9", "spread", ["0.9"]),
        ("drive_limits = true", "drive_limits = false", "parameters", ["drive.backlash_m"]),
        ('scenarios = ["jitter"]', 'scenarios = ["jiter"]', 'scenarios = ["jiter"]', ["jiter"]),
        ("hold_s = 0.2", "hold_s = 0.8", "hold_s", ["hold_s"]),
        ("delay_known = true", "delay_known = 1", "delay_known", ["delay_known"]),
        ("live_reference = true", 'live_reference = "yes"', "live_reference", ["live_reference"]),
    ],
)
def test_bad_values_are_refused_with_the_key_and_its_line(tmp_path, old, new, key, words):
    assert old in BASE, old
    text = BASE.replace(old, new, 1)
    path = write(tmp_path, text, "bad.toml")
    with pytest.raises(ConfigError) as info:
        load_experiment(path)
    message = str(info.value)
    for w in words:
        assert w in message, (w, message)
    # the line named is the offending key's (or, for a value in an inline table, its table's)
    lines = text.splitlines()
    line = info.value.line
    assert line is not None, message
    assert key.split(" ")[0] in lines[line - 1], (line, lines[line - 1], message)


def test_a_video_of_a_scenario_case_is_refused_before_anything_is_written(tmp_path):
    text = BASE.replace(
        "[video]\nenabled = false", '[video]\nenabled = false\ncases = ["mpc-live@250"]'
    )
    cfg = load_experiment(write(tmp_path, text))
    out = tmp_path / "out"
    with pytest.raises(UserError, match="not a case"):
        run_experiment(cfg, out, video=False, progress=False, log=lambda m: None)
    assert not out.exists()


@pytest.mark.parametrize("name", ["telesurgery", "step_reach", "paper_table1"])
def test_the_shipped_experiments_load(name):
    from needlebot.core.resources import experiment_file

    cfg = load_experiment(experiment_file(name))
    if name == "telesurgery":
        assert len(cfg.case_seeds) >= 5 and {s.preset for s in cfg.scenarios} >= {
            "jittery-250",
            "bursty-150",
            "drift-100-300",
        }
        assert any(c.live_reference for c in cfg.controllers)
        assert len(cfg.mismatch.parameters) >= 5 and cfg.mismatch.spread == 0.3
    if name == "paper_table1":
        assert len(cfg.case_seeds) >= 5
