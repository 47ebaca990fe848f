"""Experiments: a small variant of the paper's Table 1 end to end, determinism, resume, errors,
and the faults a run must survive (stale results, damaged files, a second run, bad input)."""

import dataclasses
import json
import textwrap
from typing import Literal

import numpy as np
import pytest

from needlebot.cli import main
from needlebot.controllers import registry
from needlebot.core.config import ConfigError
from needlebot.core.errors import UserError
from needlebot.experiment.run import LOCK_FILE, locked, run_experiment
from needlebot.experiment.spec import cases, load_experiment

#: A plug-in name that is none of the built-ins': it gets what it declares, nothing from its name.
PAPER_PLUGIN = "zz-paper-formulation"


KNOWN = 'settings = { delay_compensation = "known" }'
TINY = textwrap.dedent(
    """
    name = "tiny"
    seed = 3
    delays_ms = [0, 50]
    jobs = 1

    [sensors]
    encoder_noise_m = 5e-6

    [identification]
    duration_s = 20.0
    compare_sine = false

    [loop]
    duration_s = 1.0
    lead_in_s = 0.1

    [[controllers]]
    label = "mpc-paper"
    name = "zz-paper-formulation"
    delay_known = true
    lead_in_s = 0.0

    [[controllers]]
    label = "mpc-delay-aware"
    name = "mpc"
    delay_known = true
    {KNOWN}

    [[controllers]]
    label = "pid-paper"

    [[controllers]]
    label = "open-loop"
    delays_ms = [0]

    [[controllers]]
    label = "mpc-delay-aware-cold"
    name = "mpc"
    delay_known = true
    {KNOWN}
    lead_in_s = 0.0
    delays_ms = [50]
    supplementary = true

    [video]
    enabled = false
    """
).replace("{KNOWN}", KNOWN)


@pytest.fixture(scope="module", autouse=True)
def paper_plugin():
    """The paper's MPC under a plug-in name, declaring that it needs a model and reproduces the
    paper's MPC row (cases run inline: jobs = 1)."""
    base = registry.info("mpc-paper")
    registry.register(PAPER_PLUGIN, base.factory, needs_model=True, paper_row="MPC")
    yield
    registry.unregister(PAPER_PLUGIN)


def quiet(msg: str) -> None:
    pass


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("exp") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def tiny_run(tiny_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    cfg = load_experiment(tiny_file)
    return cfg, out, run_experiment(cfg, out, video=False, progress=False, log=lambda m: None)


def test_cases_are_controllers_times_delays(tiny_file):
    cfg = load_experiment(tiny_file)
    keys = [c.key for c in cases(cfg)]
    assert keys == [
        "mpc-paper_0ms",
        "mpc-paper_50ms",
        "mpc-delay-aware_0ms",
        "mpc-delay-aware_50ms",
        "pid-paper_0ms",
        "pid-paper_50ms",
        "open-loop_0ms",
        "mpc-delay-aware-cold_50ms",
    ]


def test_small_table1_runs_end_to_end(tiny_run):
    cfg, out, outcome = tiny_run
    results = json.loads((out / "results.json").read_text())
    rows = {(r["controller"], r["delay_ms"]): r for r in results["cases"]}
    assert len(rows) == 7
    assert {r["controller"] for r in results["cases"]} <= {
        "mpc-paper",
        "mpc-delay-aware",
        "pid-paper",
        "pid-tuned",
        "open-loop",
    }
    (cold,) = results["supplementary_cases"]
    # without the lead-in the first 50 ms of motion cannot be influenced: a larger error
    assert cold["ya_error_std_cm"] > 2 * rows[("mpc-delay-aware", 50)]["ya_error_std_cm"]
    for r in rows.values():
        assert r["error"] is None
        assert r["samples"] == 101
        for key in ("x_a_rms_mm", "y_b_max_mm", "tip_rms_mm", "tip_max_mm"):
            assert key in r
        assert not any("time" in k for k in r)  # wall-clock figures live in timing.json
        assert not any("time" in k for k in r["controller_stats"])
    # the recorded runs agree with the figures: y_a error std from the stored arrays
    with np.load(out / "runs/mpc-paper_50ms.npz") as z:
        err_cm = (z["reference_m"][:, 1] - z["blocks_m"][:, 1]) * 100
    assert rows[("mpc-paper", 50)]["ya_error_std_cm"] == pytest.approx(np.std(err_cm, ddof=1))
    # the delay hurts the paper's MPC and the delay-aware MPC (with its lead-in) beats it
    assert (
        rows[("mpc-paper", 50)]["ya_error_std_cm"] > 3 * rows[("mpc-paper", 0)]["ya_error_std_cm"]
    )
    assert (
        rows[("mpc-delay-aware", 50)]["ya_error_std_cm"]
        < rows[("mpc-paper", 50)]["ya_error_std_cm"] / 3
    )
    table = (out / "table1.md").read_text()
    # the plug-in declared the paper's MPC row; the column is there for it
    assert "| mpc-paper-50 |" in table and "Y1-MPC-50" in table.split("| mpc-paper-50 |")[1]
    assert "mpc-delay-aware-50" in table
    timing = json.loads((out / "timing.json").read_text())
    assert all("step_time_median_us" in c and "wall_time_s" in c for c in timing["cases"])
    for name in (
        "results.csv",
        "timing.json",
        "fig8_ya_trajectories.png",
        "fig9_tip_z.png",
        "fig10_ya_error.png",
        "identification/model.json",
        "identification/fig6_parameter_convergence.png",
        "identification/fig7_validation.png",
    ):
        assert (out / name).exists(), name
    timing = json.loads((out / "timing.json").read_text())
    assert set(timing["wall_time_s"]) >= {"identification_s", "runs_s", "total_s"}


@pytest.mark.slow
def test_rerun_with_the_same_seed_gives_identical_results(tiny_run, tmp_path):
    cfg, out, _ = tiny_run
    run_experiment(cfg, tmp_path, video=False, progress=False, resume=False, log=lambda m: None)
    assert (tmp_path / "results.json").read_bytes() == (out / "results.json").read_bytes()


def test_resume_reuses_complete_results(tiny_run):
    cfg, out, _ = tiny_run
    runs = sorted((out / "runs").glob("*.json"))
    before = {p: p.stat().st_mtime_ns for p in runs}
    messages = []
    run_experiment(cfg, out, video=False, progress=False, log=messages.append)
    assert {p: p.stat().st_mtime_ns for p in runs} == before
    assert any("reusing the model" in m for m in messages)


def test_unknown_key_names_the_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(TINY.replace("duration_s = 1.0", "duration_s = 1.0\nleed_in_s = 2"))
    with pytest.raises(ConfigError, match=r"bad.toml:\d+: unknown key 'loop.leed_in_s'.*lead_in_s"):
        load_experiment(path)


def test_wrong_type_names_key_and_line(tmp_path):
    path = tmp_path / "bad.toml"
    text = TINY.replace("delays_ms = [0, 50]", 'delays_ms = [0, "fifty"]')
    path.write_text(text)
    line = text.splitlines().index('delays_ms = [0, "fifty"]') + 1
    with pytest.raises(ConfigError, match=rf"bad.toml:{line}: 'delays_ms\[1\]' must be"):
        load_experiment(path)


def test_experiment_command_reports_bad_files_on_one_line(tmp_path, capsys):
    assert main(["experiment", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and len(err.strip().splitlines()) == 1
    assert "paper_table1" in err  # the shipped experiments are listed
    bad = tmp_path / "broken.toml"
    bad.write_text("name = 'x'\n[[controllers]\n")
    assert main(["experiment", str(bad)]) == 2
    assert "broken.toml" in capsys.readouterr().err


def test_unknown_controller_fails_before_running(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text(TINY.replace('label = "pid-paper"', 'label = "pid-papr"'))
    cfg = load_experiment(path)
    with pytest.raises(UserError, match="pid-papr"):
        run_experiment(cfg, tmp_path / "out", video=False, progress=False, log=quiet)
    assert not (tmp_path / "out").exists()


def test_step_experiment_writes_its_table(tmp_path):
    path = tmp_path / "steps.toml"
    path.write_text(
        textwrap.dedent(
            """
        name = "steps"
        delays_ms = [0]
        jobs = 1
        [loop]
        duration_s = 1.0
        [reference]
        kind = "tip-steps"
        targets_mm = [[10.0, 0.0, -50.0], [26.8, -14.6, -43.5]]
        [[controllers]]
        label = "pid"
        [video]
        enabled = false
        """
        )
    )
    cfg = load_experiment(path)
    run_experiment(cfg, tmp_path / "out", video=False, progress=False, log=lambda m: None)
    rows = json.loads((tmp_path / "out" / "results.json").read_text())["cases"]
    assert [r["target_mm"] for r in rows] == [[10.0, 0.0, -50.0], [26.8, -14.6, -43.5]]
    for r in rows:
        assert r["static_tip_error_mm"] < 0.05 and r["settle_time_s"] < 1.0
    table = (tmp_path / "out" / "step_reach.md").read_text()
    assert "| pid | 0 | 2 of 2 |" in table


# ---------------------------------------------------------------------------------- bad input
def tiny_with(tmp_path, old: str, new: str):
    assert old in TINY, old
    path = tmp_path / "bad.toml"
    path.write_text(TINY.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    "old,new,words",
    [
        ("seed = 3", "seed = -1", ["seed = -1 must be >= 0"]),
        ("delays_ms = [0, 50]", "delays_ms = []", ["delays_ms = []"]),
        ("lead_in_s = 0.1", "lead_in_s = 0.1\ncommand_delay_ms = 250", ["command_delay_ms"]),
        ("lead_in_s = 0.1", "lead_in_s = 0.1\nseed = 4", ["'loop.seed' is not an experiment"]),
        ('name = "tiny"', 'name = "../../x"', ["plain name"]),
        ('name = "tiny"', 'name = "/tmp/x"', ["plain name"]),
        ("duration_s = 1.0", "duration_s = nan", ["duration_s"]),
        (
            "duration_s = 1.0",
            "duration_s = 1e12",
            ["loop.duration_s = 1000000000000.0 must be > 0 and <= 3600 s"],
        ),
        (
            "delays_ms = [0, 50]",
            "delays_ms = [0, 5000]",
            ["delays_ms[1] = 5000.0 is outside 0..1000 ms"],
        ),
        ("enabled = false", "enabled = false\nwidth = 641", ["video.width", "even"]),
    ],
)
def test_bad_keys_are_refused_at_load_naming_the_key(tmp_path, old, new, words):
    with pytest.raises(ConfigError) as info:
        load_experiment(tiny_with(tmp_path, old, new))
    for w in words:
        assert w in str(info.value), (w, str(info.value))
    assert "bad.toml:" in str(info.value)


@pytest.mark.parametrize(
    "old,new,words",
    [
        ("delays_ms = [0, 50]", "delays_ms = [0, 0.5]", ["0.5", "whole number of physics"]),
        ("[loop]", "[loop]\nts_s = 0.0105", ["loop.ts_s", "whole number"]),
        ("delays_ms = [0]", "delays_ms = [2.5]", ["2.5", "whole number"]),
        ("[video]\nenabled = false", "[video]\ncases = ['nope@0']", ["video.cases", "nope"]),
        ("[video]\nenabled = false", "[video]\ncases = ['open-loop@50']", ["not a case"]),
    ],
)
def test_whole_experiment_is_checked_before_any_work(tmp_path, old, new, words):
    cfg = load_experiment(tiny_with(tmp_path, old, new))
    out = tmp_path / "out"
    with pytest.raises(UserError) as info:
        run_experiment(cfg, out, video=True, progress=False, log=quiet)
    for w in words:
        assert w in str(info.value), (w, str(info.value))
    assert not out.exists()  # nothing written


def test_step_targets_are_checked_before_any_work(tmp_path):
    cfg = load_experiment(tiny_with(tmp_path, "[[controllers]]", STEP_REF + "\n[[controllers]]"))
    with pytest.raises(UserError, match=r"targets_mm \[10.0, -5.0, -40.0\].*unreachable"):
        run_experiment(cfg, tmp_path / "out", video=False, progress=False, log=quiet)
    assert not (tmp_path / "out").exists()


STEP_REF = """
[reference]
kind = "tip-steps"
targets_mm = [[10.0, 0.0, -50.0], [10.0, -5.0, -40.0]]
"""


def test_output_paths_are_checked(tmp_path, capsys):
    cfg = load_experiment(tiny_with(tmp_path, "duration_s = 1.0", "duration_s = 0.2"))
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    with pytest.raises(UserError, match="is a file"):
        run_experiment(cfg, blocker / "out", video=False, progress=False, log=quiet)
    with pytest.raises(UserError, match='--out ""'):
        run_experiment(cfg, "", video=False, progress=False, log=quiet)
    path = tmp_path / "bad.toml"
    assert main(["experiment", str(path), "--out", "", "--no-video", "--quiet"]) == 2
    assert '--out ""' in capsys.readouterr().err


def test_second_run_into_a_folder_is_refused(tmp_path, tiny_file):
    cfg = load_experiment(tiny_file)
    out = tmp_path / "out"
    with locked(out):
        with pytest.raises(UserError, match="in use by another needlebot run"):
            run_experiment(cfg, out, video=False, progress=False, log=quiet)
    assert (out / LOCK_FILE).exists() and not (out / "results.json").exists()


# ---------------------------------------------------------------------------------- faults
def test_changing_only_jobs_or_description_reuses_every_case(tiny_run, capsys):
    cfg, out, _ = tiny_run
    runs = sorted((out / "runs").glob("*.json"))
    before = {p: p.stat().st_mtime_ns for p in runs}
    other = dataclasses.replace(cfg, jobs=2, description="another text")
    capsys.readouterr()
    run_experiment(other, out, video=False, progress=False, log=quiet)
    assert {p: p.stat().st_mtime_ns for p in runs} == before
    assert "0 run, 8 resumed" in capsys.readouterr().err


@pytest.mark.slow
def test_damaged_identification_is_redone_with_a_warning(tiny_file, tmp_path, capsys):
    cfg = load_experiment(tiny_file)
    cfg = dataclasses.replace(cfg, controllers=cfg.controllers[:1], delays_ms=(0.0,))
    out = tmp_path / "out"
    run_experiment(cfg, out, video=False, progress=False, log=quiet)
    model = out / "identification/model.json"
    model.write_text(model.read_text()[:50])
    capsys.readouterr()
    run_experiment(cfg, out, video=False, progress=False, log=quiet)
    assert f"cannot use {model}" in capsys.readouterr().err  # a warning on stderr, not stdout
    json.loads(model.read_text())  # written again, complete
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def _nan_controller(context, **settings):
    from needlebot.controllers.open_loop import make_open_loop

    ctrl = make_open_loop(context)

    class Broken:
        name = "broken"
        preview_steps = ctrl.preview_steps

        def reset(self, *a, **k):
            return ctrl.reset(*a, **k)

        def step(self, *a, **k):
            u = ctrl.step(*a, **k)
            self.n = getattr(self, "n", 0) + 1
            return u * np.nan if self.n > 20 else u

        def stats(self):
            return {}

    return Broken()


@pytest.mark.slow
def test_case_that_stops_early_gets_no_row_and_a_rerun_leaves_nothing_stale(tmp_path, capsys):
    registry.register("zz-broken", _nan_controller)
    try:
        good = tiny_with(tmp_path, 'label = "open-loop"', 'label = "open-loop"')
        text = good.read_text().replace(
            'label = "pid-paper"', 'label = "pid-paper"\nname = "pid-paper"'
        )
        broken = tmp_path / "broken.toml"
        broken.write_text(text.replace('name = "pid-paper"', 'name = "zz-broken"'))
        out = tmp_path / "out"
        args = ["experiment", "--out", str(out), "--no-video", "--quiet"]
        assert main([*args, str(good)]) == 0
        assert (out / "results.json").exists() and (out / "fig8_ya_trajectories.png").exists()
        capsys.readouterr()
        assert main([*args, str(broken)]) == 1
        err = capsys.readouterr().err
        assert "pid-paper at 0 ms stopped early" in err
        table = (out / "table1.md").read_text()
        assert "| pid-paper-0 |" not in table and "| open-loop-0 |" in table
        rows = json.loads((out / "results.json").read_text())["cases"]
        assert [r["error"] is not None for r in rows if r["controller"] == "pid-paper"] == [
            True,
            True,
        ]
        # a run that fails before its report leaves no report of the previous run behind
        (out / "runs/open-loop_0ms.json").unlink()
        bad = tmp_path / "bad2.toml"
        bad.write_text(text.replace('label = "open-loop"', 'label = "open-loop"\nname = "zz-gone"'))
        registry.register("zz-gone", _raising_controller)
        assert main([*args, str(bad)]) == 1
        assert "1 of 8 jobs failed" in capsys.readouterr().err
        for name in ("results.json", "table1.md", "results.csv", "fig8_ya_trajectories.png"):
            assert not (out / name).exists(), name
    finally:
        registry.unregister("zz-broken")
        registry.unregister("zz-gone")


_FACTORY_CALLS: list[int] = []


def _raising_controller(context, **settings):
    """A plug-in whose factory works for the up-front check (its first call) and fails when the
    case is run, so the job itself fails; a controller that raises in ``step`` instead ends its
    case early with the log kept."""
    from needlebot.controllers.open_loop import make_open_loop

    _FACTORY_CALLS.append(1)
    if len(_FACTORY_CALLS) > 1:
        raise ArithmeticError("controller bug")
    return make_open_loop(context)


@pytest.mark.slow
@pytest.mark.gl
def test_video_of_two_cases_side_by_side(tmp_path, gl_backend):
    text = TINY.replace("duration_s = 1.0", "duration_s = 0.3").replace("jobs = 1", "jobs = 2")
    video = tmp_path / "v.mp4"
    text = text.replace(
        "[video]\nenabled = false",
        f"[video]\ncases = ['pid-paper@0', 'open-loop@0']\npath = '{video}'\n"
        "width = 96\nheight = 64\nshadows = false",
    )
    path = tmp_path / "v.toml"
    path.write_text(text.replace('name = "zz-paper-formulation"\n', ""))
    cfg = load_experiment(path)
    cfg = dataclasses.replace(cfg, controllers=cfg.controllers[2:4])
    outcome = run_experiment(cfg, tmp_path / "out", progress=False, log=quiet)
    assert outcome.files["video"] == video and video.read_bytes()[4:8] == b"ftyp"
    from PIL import Image

    with Image.open(video.with_suffix(".png")) as im:
        assert im.size[0] >= 2 * 96 and im.size[1] > 64  # two cases side by side, strip below


@dataclasses.dataclass(frozen=True)
class TypedSettings:
    mode: Literal["fast", "exact"] = "fast"
    steps: int = 3


@pytest.mark.parametrize(
    "settings,words",
    [
        ('{ mode = "exakt" }', ["settings.mode", "'fast', 'exact'", "did you mean 'exact'"]),
        ("{ steps = 10.5 }", ["settings.steps", "must be an integer", "float 10.5"]),
        ("{ stepz = 1 }", ["unknown key", "did you mean 'steps'"]),
    ],
)
def test_controller_settings_are_checked_by_their_declared_type_first(tmp_path, settings, words):
    from needlebot.controllers.open_loop import make_open_loop

    registry.register(
        "zz-typed", lambda ctx, **kw: make_open_loop(ctx), settings_type=TypedSettings
    )
    try:
        path = tiny_with(
            tmp_path,
            'label = "open-loop"\n',
            f'label = "open-loop"\nname = "zz-typed"\nsettings = {settings}\n',
        )
        with pytest.raises(ConfigError) as info:  # at load, with the file line
            load_experiment(path)
        line = path.read_text().splitlines().index('name = "zz-typed"') + 2
        assert str(info.value).startswith(f"{path}:{line}: ")
        for w in words:
            assert w in str(info.value), (w, str(info.value))
        # a config made in Python is checked before any work: nothing written
        cfg = load_experiment(tiny_with(tmp_path, "zz", "zz"))
        spec = dataclasses.replace(cfg.controllers[3], name="zz-typed", settings={"steps": 1.5})
        cfg = dataclasses.replace(cfg, controllers=(*cfg.controllers[:3], spec))
        with pytest.raises(UserError, match="controller 'open-loop'.*settings.steps"):
            run_experiment(cfg, tmp_path / "out", video=False, progress=False, log=quiet)
        assert not (tmp_path / "out").exists()
    finally:
        registry.unregister("zz-typed")
