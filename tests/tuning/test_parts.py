"""The tuning package's parts: definitions, the space, aggregates, storage URLs, best.toml."""

from __future__ import annotations

import tomllib

import optuna
import pytest

from needlebot.controllers import registry
from needlebot.controllers.registry import SearchParam
from needlebot.core.config import TomlDocument, index_lines
from needlebot.core.errors import UserError
from needlebot.tuning.definition import load_definition, parse_space
from needlebot.tuning.objective import aggregate
from needlebot.tuning.outputs import best_toml, toml_value
from needlebot.tuning.protocol import CaseRunner, protocol_cases
from needlebot.tuning.space import check_setting_names, resolve_space, suggest
from needlebot.tuning.storage import display_url


def _doc(text: str) -> TomlDocument:
    return TomlDocument("t.toml", tomllib.loads(text), index_lines(text))


def test_space_tables_become_search_params():
    doc = _doc(
        "[space.kp]\nlow = 0.1\nhigh = 2.0\nlog = true\n"
        "[space.n]\nlow = 2\nhigh = 9\nint = true\n"
        '[space.form]\nchoices = ["position", "velocity"]\n'
    )
    space = parse_space(doc.data["space"], doc)
    assert space["kp"] == SearchParam(low=0.1, high=2.0, log=True)
    assert space["n"] == SearchParam(low=2, high=9, integer=True)
    assert space["form"].choices == ("position", "velocity")


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[space.kp]\nlow = 3.0\nhigh = 2.0\n", "t.toml:1: 'space.kp': search range low = 3.0"),
        ("[space.kp]\nlow = 0.0\nhigh = 2.0\nlog = true\n", "log-scale search range"),
        ("[space.kp]\nlow = 0.1\nhgih = 2.0\n", "t.toml:3: unknown key 'space.kp.hgih'"),
        ("[space.kp]\nlow = 0.1\nhigh = 2.5\nint = true\n", "whole low and high"),
        ("[space.kp]\nchoices = []\n", "is empty"),
        ("[space.kp]\nlow = 0.1\nhigh = 1.0\nchoices = [1]\n", "either choices or low/high"),
    ],
)
def test_bad_space_tables_name_the_key_and_line(text, needle):
    doc = _doc(text)
    with pytest.raises(UserError, match=None) as info:
        parse_space(doc.data["space"], doc)
    assert needle in str(info.value)


def test_settings_are_checked_against_a_declared_settings_type():
    from needlebot.controllers.pid import PIDSettings

    info = registry.ControllerInfo(
        name="p",
        factory=lambda ctx, **kw: None,
        settings_type=PIDSettings,
        search_space={"kp": SearchParam(low=0.01, high=1.0)},
    )
    assert resolve_space({}, info) == {"kp": SearchParam(low=0.01, high=1.0)}
    with pytest.raises(UserError, match="has no setting 'kq'; valid: anti_windup"):
        check_setting_names({"kq": 1.0}, info, what="space")
    bare = registry.ControllerInfo(name="b", factory=lambda ctx, **kw: None)
    with pytest.raises(UserError, match="declares no default search space"):
        resolve_space({}, bare)


def test_suggest_uses_each_kind_of_range():
    space = {
        "a": SearchParam(low=1e-3, high=1.0, log=True),
        "n": SearchParam(low=2, high=5, integer=True),
        "c": SearchParam(choices=("x", "y")),
    }
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    trial = study.ask()
    values = suggest(trial, space)
    assert 1e-3 <= values["a"] <= 1.0 and isinstance(values["n"], int) and values["c"] in "xy"
    dists = trial.distributions
    assert dists["a"].log and isinstance(dists["n"], optuna.distributions.IntDistribution)


def test_aggregates():
    values = [1.0, 2.0, 3.0, 10.0]
    assert aggregate(values, "mean") == 4.0
    assert aggregate(values, "median") == 2.5
    assert aggregate(values, "max") == 10.0
    assert aggregate(values, "p95") == pytest.approx(3.0 + 0.85 * 7.0)


def test_display_url_drops_the_password():
    assert display_url("postgresql://bob:s3cret@db.example:5432/tune") == (
        "postgresql://bob@db.example:5432/tune"
    )
    assert "s3cret" not in display_url("postgresql://bob@h/db?password=s3cret&sslmode=require")
    assert display_url("postgresql://bob@h:1/db") == "postgresql://bob@h:1/db"


def test_best_toml_is_a_pasteable_controllers_block():
    settings = {"kp": 0.25, "n": 3, "form": "position", "ff": True, "band": float("inf")}
    text = best_toml(
        {
            "best_settings": settings,
            "best_trial": 7,
            "study": "s",
            "objective": "mean of m",
            "best_value": 0.1,
            "baseline_value": 0.2,
            "n_trials": 9,
            "label": "pid-x",
            "controller": "pid",
        }
    )
    (block,) = tomllib.loads(text)["controllers"]
    assert block == {"label": "pid-x", "name": "pid", "settings": settings}
    assert tomllib.loads(f"v = {toml_value([1, 2.5, 'a'])}")["v"] == [1, 2.5, "a"]


def test_shipped_definitions_load():
    """tune_pid: the Table 1 protocol at the four delays; tune_mpc: the robustness scenarios."""
    keys = {
        "tune_pid": ["0ms_seed0", "50ms_seed0", "150ms_seed0", "250ms_seed0"],
        "tune_mpc": [
            f"{name}_seed{seed}"
            for name in ("bursty-150", "drift-100-300", "jittery-250")
            for seed in (0, 1)
        ],
    }
    for name in ("tune_pid", "tune_mpc"):
        defn = load_definition(f"experiments/{name}.toml")
        assert sorted(c.key for c in protocol_cases(defn.protocol)) == sorted(keys[name])
        assert defn.objective.metric == "ya_error_std_cm"
        info = registry.info(defn.controller.name)
        resolve_space(defn.space, info)


def test_a_protocol_case_is_the_experiments_own_case():
    """The runner goes through the experiment's assembly: the same case, the same metrics."""
    from needlebot.core.config import build
    from needlebot.experiment.assemble import run_case
    from needlebot.experiment.spec import Case, ExperimentConfig
    from needlebot.tuning.protocol import ProtocolCase, experiment_protocol

    cfg = build(
        ExperimentConfig,
        {
            "name": "x",
            "seed": 4,
            "loop": {"duration_s": 0.3, "lead_in_s": 0.0},
            "sensors": {"encoder_noise_m": 5e-6},
            "controllers": [{"label": "p", "name": "pid", "settings": {"kp": 0.2}}],
        },
    )
    expected, _ = run_case(cfg, Case("p", 50.0), None)
    runner = CaseRunner(experiment_protocol(cfg, [50.0], [4]), "pid", None)
    got = runner.run(ProtocolCase(50.0, 4), {"kp": 0.2})
    assert got.metrics == expected.metrics and got.error is None
    assert "ya_error_std_cm" in got.metrics and "step_time_max_us" not in got.metrics
    other = runner.run(ProtocolCase(50.0, 4), {"kp": 0.4})
    assert other.metrics["ya_error_std_cm"] != got.metrics["ya_error_std_cm"]


def test_a_protocol_over_a_link_scenario_runs_the_experiments_scenario_case():
    """A tuning protocol may name link scenarios and a plant mismatch: its cases are each
    scenario at each seed, each the experiment's own case (its link, its seed's plant)."""
    from needlebot.core.config import build
    from needlebot.experiment.assemble import run_case
    from needlebot.experiment.spec import Case, ExperimentConfig
    from needlebot.tuning.protocol import ProtocolCase, load_protocol

    table = {
        "seed": 1,
        "seeds": [1, 2],
        "delays_ms": [],
        "loop": {"duration_s": 0.3, "lead_in_s": 0.2},
        "mismatch": {"parameters": ["screw_friction_n"], "spread": 0.3},
        "scenarios": [{"name": "far", "preset": "jittery-250"}],
    }
    protocol = load_protocol(table)
    assert [c.key for c in protocol_cases(protocol)] == ["far_seed1", "far_seed2"]
    cfg = build(
        ExperimentConfig,
        {
            **{k: v for k, v in table.items() if k != "seeds"},
            "seeds": [1, 2],
            "name": "x",
            "controllers": [{"label": "p", "name": "pid", "settings": {"kp": 0.2}}],
        },
    )
    expected, _ = run_case(cfg, Case("p", 250.0, None, "far", 2), None)
    got = CaseRunner(protocol, "pid", None).run(ProtocolCase(250.0, 2, None, "far"), {"kp": 0.2})
    assert got.metrics == expected.metrics and got.error is None
