"""The one checker of numeric settings: every numeric setting that reaches the physics, the loop,
the link, the sensors or the reference declares a range, and a value outside it is refused with a
message naming the key, its file line and the range."""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path

import pytest

from needlebot.controllers.mpc import MPCSettings
from needlebot.controllers.pid import PIDSettings
from needlebot.core.checks import (
    Bound,
    BoundError,
    bounds,
    check_fields,
    check_range,
    declared_bounds,
    whole_steps,
)
from needlebot.core.config import ConfigError, build, load_toml
from needlebot.core.errors import UserError
from needlebot.experiment.spec import (
    ControllerSpec,
    ExperimentConfig,
    ReferenceSpec,
    TuneSpec,
    VideoSpec,
    load_experiment,
)
from needlebot.experiment.variation import MismatchSpec
from needlebot.identification.params import IdentificationParams
from needlebot.kinematics import Geometry
from needlebot.link import ChannelParams, PlayoutParams
from needlebot.loop import ImagingParams, LoopParams
from needlebot.plant import PlantParams, SensorParams
from needlebot.plant.drive import DriveParams
from needlebot.plant.tissue import TissueParams

#: Every parameter dataclass of the data flow (physics, sensors, loop, link, reference, the
#: controllers' and the identification's settings, the experiment file's tables).
SETTINGS = (
    Geometry,
    PlantParams,
    SensorParams,
    DriveParams,
    TissueParams,
    LoopParams,
    ImagingParams,
    ChannelParams,
    PlayoutParams,
    MPCSettings,
    PIDSettings,
    IdentificationParams,
    ReferenceSpec,
    ControllerSpec,
    TuneSpec,
    VideoSpec,
    MismatchSpec,
    ExperimentConfig,
)
#: Numeric fields checked another way (a tuple whose items have different meanings).
CHECKED_OTHERWISE = {
    ("PlantParams", "screw_solimp"),
    ("PlantParams", "stop_solimp"),
    ("PlantParams", "friction_solimp"),
}


def _numeric(tp: typing.Any) -> bool:
    text = str(tp)
    return ("float" in text or "int" in text) and "bool" not in text.replace("| None", "")


@pytest.mark.parametrize("cls", SETTINGS, ids=lambda c: c.__name__)
def test_every_numeric_setting_declares_its_range(cls: type) -> None:
    hints = typing.get_type_hints(cls)
    declared = declared_bounds(cls)
    missing = [
        f.name
        for f in dataclasses.fields(cls)
        if f.init
        and _numeric(hints[f.name])
        and f.name not in declared
        and (cls.__name__, f.name) not in CHECKED_OTHERWISE
    ]
    assert not missing, f"{cls.__name__}: no bounds on {missing}"
    # and the defaults lie inside them (the paper's configuration is unchanged)
    cls_defaults = {
        f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING
    }
    for name, bound in declared.items():
        value = cls_defaults.get(name)
        for v in value if isinstance(value, tuple) else (value,):
            if isinstance(v, tuple):
                assert all(bound.accepts(float(x)) for x in v), (name, v)
            elif v is not None:
                assert bound.accepts(float(v)), (cls.__name__, name, v, bound)


def _doc(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\n' + body)
    return path


CONTROLLER = '[[controllers]]\nlabel = "pid"\n'

#: (the file's body, the key's line, the message expected): the four values that passed silently
#: before, and one new bound of each dataclass.
CASES = [
    (
        "[sensors]\nencoder_noise_m = 1e30\n" + CONTROLLER,
        3,
        "sensors.encoder_noise_m = 1e+30 is outside 0..0.001 m",
    ),
    (
        "[reference]\nclip_m = -0.01\n" + CONTROLLER,
        3,
        "reference.clip_m = -0.01 must be > 0 and <= 0.1 m",
    ),
    (
        CONTROLLER + "lead_in_s = 1e9\n",
        4,
        "controllers[0].lead_in_s = 1000000000.0 is outside -1..3600 s",
    ),
    (
        "[identification]\nduration_s = 1e9\n" + CONTROLLER,
        3,
        "identification.duration_s = 1000000000.0 must be > 0 and <= 3600 s",
    ),
    (
        "[plant]\nservo_timeconst_s = 0\n" + CONTROLLER,
        3,
        "plant.servo_timeconst_s = 0.0 must be > 0 and <= 10 s",
    ),
    (
        "[plant]\nsolver_iterations = 0\n" + CONTROLLER,
        3,
        "plant.solver_iterations = 0 is outside 1..10000",
    ),
    (
        "[plant.drive]\nbacklash_m = 0.5\n" + CONTROLLER,
        3,
        "plant.drive.backlash_m = 0.5 is outside 0..0.001 m",
    ),
    (
        "[plant.tissue]\naxial_peak_n = 500\n" + CONTROLLER,
        3,
        "plant.tissue.axial_peak_n = 500.0 is outside 0..50 N",
    ),
    ("[geometry]\nh = 3.0\n" + CONTROLLER, 3, "geometry.h = 3.0 must be > 0 and <= 1 m"),
    ("[loop]\nts_s = 2.0\n" + CONTROLLER, 3, "loop.ts_s = 2.0 must be > 0 and <= 1 s"),
    (
        "[loop]\nmeasurement_delay_ms = 2000\n" + CONTROLLER,
        3,
        "loop.measurement_delay_ms = 2000.0 is outside 0..1000 ms",
    ),
    (
        "[loop.imaging]\nnoise_m = 1.0\n" + CONTROLLER,
        3,
        "loop.imaging.noise_m = 1.0 is outside 0..0.001 m",
    ),
    (
        "[loop.playout]\nplayout_delay_ms = -5\n" + CONTROLLER,
        3,
        "loop.playout.playout_delay_ms = -5.0 is outside 0..1000 ms",
    ),
    (
        '[[scenarios]]\nname = "s"\npreset = "lan"\nuplink = { loss = 1.5 }\n' + CONTROLLER,
        5,
        "loss = 1.5 is outside 0..1",
    ),
    (
        "[reference]\nstart_tip_mm = [0, 0, -5e4]\n" + CONTROLLER,
        3,
        "reference.start_tip_mm[2] = -50000.0 is outside -1000..1000 mm",
    ),
    (
        "[reference]\namplitude_m = 2.0\n" + CONTROLLER,
        3,
        "reference.amplitude_m = 2.0 is outside 0..0.1 m",
    ),
    ("delays_ms = [0, 10, -3]\n" + CONTROLLER, 2, "delays_ms[2] = -3.0 is outside 0..1000 ms"),
    (
        CONTROLLER + "delays_ms = [1e6]\n",
        4,
        "controllers[0].delays_ms[0] = 1000000.0 is outside 0..1000 ms",
    ),
    (
        CONTROLLER + "settings = { kp = 1e9 }\n",
        4,
        "controllers[0].settings.kp = 1000000000.0 is outside 0..1e+06",
    ),
    (
        '[[controllers]]\nlabel = "m"\nname = "mpc"\nsettings = { delay_quantile = 0.2 }\n',
        5,
        "controllers[0].settings.delay_quantile = 0.2 is outside 0.5..1",
    ),
    ("jobs = 1000\n" + CONTROLLER, 2, "jobs = 1000 is outside 0..256"),
    ("[mismatch]\nspread = 0.9\n" + CONTROLLER, 3, "mismatch.spread = 0.9 must be > 0 and <= 0.5"),
    ("[video]\nfps = 1000\n" + CONTROLLER, 3, "video.fps = 1000.0 is outside 1..240 frames/s"),
]


@pytest.mark.parametrize(
    ("body", "line", "message"), CASES, ids=[c[2].split(" ")[0] for c in CASES]
)
def test_a_value_out_of_range_names_the_key_its_line_and_the_range(
    tmp_path: Path, body: str, line: int, message: str
) -> None:
    with pytest.raises(ConfigError) as info:
        load_experiment(_doc(tmp_path, body))
    text = str(info.value)
    assert message in text, text
    assert text.startswith(f"{tmp_path / 'bad.toml'}:{line}: "), text
    assert "\n" not in text


def test_a_setting_built_from_python_names_its_table() -> None:
    with pytest.raises(BoundError, match=r"SensorParams.encoder_noise_m = 1e\+30 is outside"):
        SensorParams(encoder_noise_m=1e30)
    with pytest.raises(UserError, match=r"drive.screw_efficiency = 0.0 is outside 0.01..1"):
        DriveParams(screw_efficiency=0.0)
    with pytest.raises(UserError, match=r"loop.lead_in_s = inf is not finite; need 0..3600 s"):
        LoopParams(lead_in_s=math.inf)
    with pytest.raises(UserError, match=r"mpc.np_steps = 5000 is outside 1..2000 periods"):
        MPCSettings(np_steps=5000, nc_steps=10)
    with pytest.raises(UserError, match=r"identification.na = 1.5 must be a whole number"):
        IdentificationParams(na=1.5)  # type: ignore[arg-type]


def test_infinity_only_where_the_bound_is_infinite() -> None:
    assert PIDSettings(integral_band_m=math.inf).integral_band_m == math.inf  # a plain PID
    assert MPCSettings(max_motor_speed_rad_s=math.inf).max_motor_speed_rad_s == math.inf
    with pytest.raises(UserError, match="not finite"):
        PIDSettings(kp=math.inf)
    with pytest.raises(UserError, match="nan is not finite"):
        PIDSettings(integral_band_m=math.nan)


def test_bound_ends_and_texts() -> None:
    closed = Bound(0.0, 10.0, "ms")
    assert closed.accepts(0.0) and closed.accepts(10.0) and not closed.accepts(10.0001)
    assert closed.describe() == "0..10 ms"
    half = Bound(0.0, 1.0, low_open=True)
    assert not half.accepts(0.0) and half.accepts(1e-300) and half.accepts(1.0)
    assert half.describe() == "> 0 and <= 1"
    assert Bound(0.0, math.inf, "s").describe() == ">= 0 s"
    assert not Bound(0.0, 1.0, high_open=True).accepts(1.0)
    with pytest.raises(ValueError, match="low must not exceed high"):
        bounds(2.0, 1.0)


def test_check_fields_skips_none_and_refuses_non_numbers() -> None:
    @dataclasses.dataclass(frozen=True)
    class Timing:
        delay_ms: float | None = dataclasses.field(default=None, metadata=bounds(0, 5, "ms"))
        items: tuple = dataclasses.field(default=(), metadata=bounds(0, 1))

    check_fields(Timing())
    check_fields(Timing(2.0, ((0.5, 1.0), (0.0,))))
    with pytest.raises(BoundError, match=r"timing.items\[1\]\[0\] = 2 is outside 0..1") as info:
        check_fields(Timing(1.0, ((0.5,), (2,))), "timing")
    assert info.value.key == "items"
    with pytest.raises(BoundError, match="Timing.delay_ms must be a finite number, got 'x'"):
        check_fields(Timing("x"))  # type: ignore[arg-type]
    with pytest.raises(UserError, match="--speed = -1 is outside 0..2"):
        check_range("--speed", -1, 0, 2)


def test_build_names_the_nested_key_of_a_bound() -> None:
    with pytest.raises(ConfigError) as info:
        build(PlantParams, {"drive": {"nut_mass_kg": 0.0}}, source="p.toml", prefix="plant")
    assert info.value.key == "plant.drive.nut_mass_kg"
    assert str(info.value) == "p.toml: plant.drive.nut_mass_kg = 0.0 is outside 1e-06..10 kg"


def test_whole_steps() -> None:
    assert whole_steps(0.01, 0.001, "ts_s") == 10
    assert whole_steps(0.0, 0.001, "delay", allow_zero=True) == 0
    with pytest.raises(UserError, match="ts_s = 0 ms must be a positive whole number of physics"):
        whole_steps(0.0, 0.001, "ts_s")
    with pytest.raises(UserError, match=r"delay = 0.5 ms must be a whole number of physics steps"):
        whole_steps(0.0005, 0.001, "delay", allow_zero=True)
    with pytest.raises(UserError, match="whole number"):
        whole_steps(math.nan, 0.001, "delay", allow_zero=True)


def test_every_limit_lives_in_core_limits() -> None:
    """The figures shared by several settings are defined once: the modules that used to define
    their own MAX_DELAY_MS now read the one of core/limits.py."""
    from needlebot.controllers.mpc import settings as mpc_settings
    from needlebot.core import limits
    from needlebot.link import channel, playout
    from needlebot.loop import params

    for module in (mpc_settings, channel, playout, params):
        assert module.MAX_DELAY_MS is limits.MAX_DELAY_MS
    root = Path(__file__).resolve().parents[2] / "needlebot"
    defined = [
        p.relative_to(root).as_posix()
        for p in root.rglob("*.py")
        if "\nMAX_DELAY_MS =" in p.read_text() or "\nMAX_DURATION_S =" in p.read_text()
    ]
    assert defined == ["core/limits.py"]


def test_the_paper_experiment_still_loads_with_its_values() -> None:
    root = Path(__file__).resolve().parents[2]
    cfg = load_experiment(root / "experiments" / "paper_table1.toml")
    doc = load_toml(root / "experiments" / "paper_table1.toml")
    assert cfg.loop.duration_s == float(doc.data["loop"]["duration_s"])
