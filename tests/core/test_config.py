"""Experiment-file loading: line index, typed building, errors naming file/key/line, hashing."""

from __future__ import annotations

import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import pytest

from needlebot.core.config import (
    ConfigError,
    build,
    index_lines,
    load_config,
    load_toml,
    stable_hash,
    to_dict,
)
from needlebot.core.errors import UserError


@dataclass(frozen=True)
class Plant:
    lead_m_per_rev: float = 0.002
    friction_n: float = 0.5
    axes: tuple[str, ...] = ("xa", "ya", "xb", "yb")


@dataclass(frozen=True)
class Controller:
    kind: Literal["mpc-paper", "mpc-delay-aware", "pid-paper"]
    settings: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Run:
    controller: Controller
    delay_ms: int = 0
    noise_std_m: float | None = None

    def __post_init__(self) -> None:
        if self.delay_ms < 0:
            raise ValueError(f"delay_ms must be >= 0, got {self.delay_ms}")


@dataclass(frozen=True)
class Experiment:
    name: str
    duration_s: float
    plant: Plant = field(default_factory=Plant)
    runs: tuple[Run, ...] = ()
    seeds: list[int] = field(default_factory=list)
    video: bool = True
    weights: tuple[float, float] = (1.0, 0.1)
    out: Path = Path("out")


GOOD = """\
# the paper's experiment
name = "table1"
duration_s = 10          # int accepted for a float
seeds = [1, 2]

[plant]
lead_m_per_rev = 0.004

[[runs]]
delay_ms = 0
controller = { kind = "mpc-paper", settings = { horizon = 20, q = [1.0, 2.0] } }

[[runs]]
delay_ms = 250
noise_std_m = 1e-5
[runs.controller]
kind = "pid-paper"
settings.kp = 3.5
"""


def write(tmp_path: Path, text: str, name: str = "x.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def error_of(tmp_path: Path, text: str, cls: type = Experiment) -> ConfigError:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(cls, path)
    return info.value


def test_good_file_builds_nested_typed_config(tmp_path: Path) -> None:
    cfg = load_config(Experiment, write(tmp_path, GOOD))
    assert cfg.name == "table1"
    assert cfg.duration_s == 10.0 and isinstance(cfg.duration_s, float)
    assert cfg.plant == Plant(lead_m_per_rev=0.004)  # friction_n, axes: defaults
    assert cfg.seeds == [1, 2]
    assert cfg.video is True and cfg.weights == (1.0, 0.1) and cfg.out == Path("out")
    first, second = cfg.runs
    assert first == Run(Controller("mpc-paper", {"horizon": 20, "q": [1.0, 2.0]}), 0, None)
    assert second.controller == Controller("pid-paper", {"kp": 3.5})
    assert second.delay_ms == 250 and second.noise_std_m == 1e-5


def test_line_index_covers_headers_arrays_of_tables_dotted_and_inline(tmp_path: Path) -> None:
    lines = load_toml(write(tmp_path, GOOD)).lines
    assert lines["name"] == 2
    assert lines["seeds[1]"] == 4
    assert lines["plant"] == 6 and lines["plant.lead_m_per_rev"] == 7
    assert lines["runs[0]"] == 9 and lines["runs[0].delay_ms"] == 10
    assert lines["runs[0].controller.settings.horizon"] == 11
    assert lines["runs[0].controller.settings.q[1]"] == 11
    assert lines["runs[1]"] == 13 and lines["runs[1].noise_std_m"] == 15
    assert lines["runs[1].controller"] == 16 and lines["runs[1].controller.settings.kp"] == 18


def test_line_index_skips_multiline_strings_and_arrays_and_quotes_keys() -> None:
    text = textwrap.dedent('''\
        doc = """
        fake = 1
        """
        values = [
          1, # one
          2,
        ]
        site."a.b" = 'x'
        [[outer]]
        [[outer.inner]]
        k = 1
        [[outer]]
        [[outer.inner]]
        [[outer.inner]]
        k = 2
        ''')
    lines = index_lines(text)
    assert "fake" not in lines
    assert lines["values[1]"] == 6
    assert lines['site."a.b"'] == 8
    assert lines["outer[0].inner[0].k"] == 11
    assert lines["outer[1]"] == 12 and lines["outer[1].inner[1].k"] == 15


def test_unknown_key_names_file_line_and_suggestion(tmp_path: Path) -> None:
    err = error_of(tmp_path, GOOD.replace("lead_m_per_rev", "leed_m_per_rev"))
    assert str(err) == (
        f"{tmp_path / 'x.toml'}:7: unknown key 'plant.leed_m_per_rev' "
        "(did you mean 'lead_m_per_rev'?)"
    )
    assert err.key == "plant.leed_m_per_rev" and err.line == 7


def test_unknown_key_without_close_match_lists_valid_keys(tmp_path: Path) -> None:
    err = error_of(tmp_path, 'name = "a"\nduration_s = 1.0\nzzz = 3\n')
    assert ":3: unknown key 'zzz' (valid keys: name, duration_s, plant," in str(err)


def test_wrong_type_names_key_line_and_value(tmp_path: Path) -> None:
    err = error_of(tmp_path, GOOD.replace("duration_s = 10 ", "duration_s = 'ten'"))
    assert str(err).endswith("x.toml:3: 'duration_s' must be a float, got string 'ten'")


@pytest.mark.parametrize(
    ("old", "new", "line", "message"),
    [
        (
            "delay_ms = 250",
            "delay_ms = 2.5e2",
            14,
            "'runs[1].delay_ms' must be an integer, got float 250.0",
        ),
        (
            "delay_ms = 250",
            "delay_ms = true",
            14,
            "'runs[1].delay_ms' must be an integer, got boolean true",
        ),
        ("seeds = [1, 2]", "seeds = [1, 'b']", 4, "'seeds[1]' must be an integer, got string 'b'"),
        (
            'kind = "pid-paper"',
            'kind = "pid-papr"',
            17,
            "'runs[1].controller.kind' must be one of 'mpc-paper', 'mpc-delay-aware', "
            "'pid-paper', got string 'pid-papr' (did you mean 'pid-paper'?)",
        ),
        (
            "[plant]\nlead_m_per_rev = 0.004",
            "plant = 3",
            6,
            "'plant' must be a table, got integer 3",
        ),
        (
            "seeds = [1, 2]",
            "seeds = [1, 2]\nweights = [1.0]",
            5,
            "'weights' must be an array of 2 items, got 1",
        ),
        (
            "delay_ms = 250",
            "delay_ms = -5",
            13,  # __post_init__ errors: the table's line
            "invalid 'runs[1]': delay_ms must be >= 0, got -5",
        ),
    ],
)
def test_type_errors(tmp_path: Path, old: str, new: str, line: int, message: str) -> None:
    assert old in GOOD
    err = error_of(tmp_path, GOOD.replace(old, new))
    assert err.line == line
    assert err.detail == message


def test_missing_required_key_points_at_its_table(tmp_path: Path) -> None:
    err = error_of(tmp_path, GOOD.replace('kind = "pid-paper"\n', ""))
    assert err.detail == "missing required key 'runs[1].controller.kind'"
    assert err.line == 16  # the [runs.controller] header
    err = error_of(tmp_path, "duration_s = 1\n")
    assert str(err).endswith("x.toml: missing required key 'name'")


def test_invalid_toml_reports_line(tmp_path: Path) -> None:
    err = error_of(tmp_path, 'name = "a"\nduration_s = = 1\n')
    assert err.line == 2 and "invalid TOML" in str(err)


def test_build_from_dict_with_prefix() -> None:
    plant = build(Plant, {"friction_n": 1}, prefix="plant")
    assert plant == Plant(friction_n=1.0)
    expected = r"^<dict>: 'plant.axes\[0\]' must be a string, got integer 1$"
    with pytest.raises(ConfigError, match=expected):
        build(Plant, {"axes": [1]}, prefix="plant")
    with pytest.raises(ConfigError, match="'noise_std_m' must be a float, got string 'x'"):
        build(Run, {"controller": {"kind": "mpc-paper"}, "noise_std_m": "x"})
    run = build(Run, {"controller": {"kind": "mpc-paper"}, "noise_std_m": None})
    assert run.noise_std_m is None


def test_to_dict_round_trips_and_hash_is_stable(tmp_path: Path) -> None:
    cfg = load_config(Experiment, write(tmp_path, GOOD))
    plain = to_dict(cfg)
    assert plain["runs"][1]["controller"] == {"kind": "pid-paper", "settings": {"kp": 3.5}}
    assert plain["out"] == "out" and plain["weights"] == [1.0, 0.1]
    assert build(Experiment, plain) == cfg
    assert stable_hash(plain) == stable_hash(cfg)
    # pinned: the digest must not depend on the process (no Python hash()) or on dict order
    assert stable_hash({"b": 1, "a": [1.5, None]}) == stable_hash({"a": [1.5, None], "b": 1})
    assert stable_hash({"a": 1}) == (
        "015abd7f5cc57a2dd94b7590f04ad8084273905ee33ec5cebeae62276a97f862"
    )
    other = load_config(Experiment, write(tmp_path, GOOD.replace("kp = 3.5", "kp = 3.6")))
    assert stable_hash(other) != stable_hash(cfg)


@dataclass(frozen=True)
class Checked:
    low: float = 0.0
    high: float = 1.0

    def __post_init__(self) -> None:
        if self.high <= self.low:
            err = UserError(f"high = {self.high} must be above low = {self.low}")
            err.key = "high"  # type: ignore[attr-defined]
            raise err


@dataclass(frozen=True)
class CheckedDoc:
    range: Checked = Checked()


def test_config_errors_are_user_errors_pointing_at_the_checked_key(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text("[range]\nlow = 2.0\n\nhigh = 1.0\n")
    with pytest.raises(UserError, match=r"c.toml:4: high = 1.0 must be above low = 2.0"):
        load_config(CheckedDoc, path)
