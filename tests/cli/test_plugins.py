"""Plug-ins reach the command line: ``--plugin MODULE`` and ``NEEDLEBOT_PLUGINS`` import a user's
module (in real subprocesses) before any command and in every worker process; its settings are
checked like a built-in's; ``reach --set KEY=VALUE`` passes them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from needlebot.core import plugins

ROOT = Path(__file__).resolve().parents[2]

#: A user's plug-in: a proportional controller with feed-forward, registered at import with a
#: settings dataclass (ranges declared like a built-in's); its stats echo its gain.
PLUGIN = textwrap.dedent(
    """
    from dataclasses import dataclass, field

    import numpy as np

    from needlebot.controllers import register
    from needlebot.core.checks import bounds, check_fields
    from needlebot.core.config import build


    @dataclass(frozen=True)
    class CliPSettings:
        kp: float = field(default=0.5, metadata=bounds(0.0, 10.0))

        def __post_init__(self):
            check_fields(self, "cli-p")


    class CliP:
        preview_steps = 1

        def __init__(self, context, settings):
            self.name, self.ctx, self.kp = "cli-p", context, settings.kp

        def reset(self, measurement, u0_rad):
            pass

        def step(self, measurement, reference_m):
            r, y = reference_m[0], measurement.blocks_m
            u = (r + self.kp * (r - y)) / self.ctx.m_per_rad
            return np.clip(u, self.ctx.u_min_rad, self.ctx.u_max_rad)

        def stats(self):
            return {"kp": float(self.kp)}


    def make_cli_p(context, **settings):
        return CliP(context, build(CliPSettings, settings, source="controller 'cli-p'"))


    register("cli-p", make_cli_p, settings_type=CliPSettings)
    """
)

#: Run in a subprocess: the pool's worker sees the parent's plug-ins (and only those).
POOL_SCRIPT = textwrap.dedent(
    """
    import sys
    from needlebot.controllers.registry import available
    from needlebot.core import plugins
    from needlebot.jobs.pool import WorkerPool

    if __name__ == "__main__":
        if sys.argv[1] == "load":
            plugins.load_plugins(["nb_cli_plugin"])
        with WorkerPool(1) as pool:
            print("cli-p" in pool.submit(available).result())
    """
)


@pytest.fixture
def plugin_dir(tmp_path: Path) -> Path:
    (tmp_path / "nb_cli_plugin.py").write_text(PLUGIN)
    (tmp_path / "nb_other_plugin.py").write_text("LOADED = True\n")
    (tmp_path / "nb_broken_plugin.py").write_text("raise RuntimeError('no licence')\n")
    return tmp_path


def _env(plugin_dir: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != plugins.ENV_VAR}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(plugin_dir)])
    env.update(extra)
    return env


def _needlebot(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "needlebot", *args],
        env=env,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


REACH = ["reach", "--controller", "cli-p", "--tip-mm", "1,1,-50", "--duration-s", "0.2", "--json"]


@pytest.mark.slow
def test_plugin_flag_and_set_reach_the_controller(plugin_dir: Path, tmp_path: Path) -> None:
    proc = _needlebot(
        ["--plugin", "nb_cli_plugin", *REACH, "--set", "kp=0.8"], _env(plugin_dir), tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["controller"] == "cli-p"
    assert out["controller_stats"]["kp"] == 0.8  # --set reached the factory
    # after the subcommand too, and the default setting without --set
    proc = _needlebot([*REACH, "--plugin=nb_cli_plugin"], _env(plugin_dir), tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["controller_stats"]["kp"] == 0.5


@pytest.mark.slow
def test_environment_variable_imports_plugins(plugin_dir: Path, tmp_path: Path) -> None:
    env = _env(plugin_dir, NEEDLEBOT_PLUGINS="nb_other_plugin:nb_cli_plugin")
    proc = _needlebot([*REACH, "--set", "kp=0.25"], env, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["controller_stats"]["kp"] == 0.25


@pytest.fixture
def in_process(plugin_dir: Path, monkeypatch: pytest.MonkeyPatch):
    """``main`` in this process with the plug-ins importable; what they register is removed
    afterwards."""
    from needlebot.controllers import registry

    monkeypatch.syspath_prepend(str(plugin_dir))
    monkeypatch.delenv(plugins.ENV_VAR, raising=False)
    yield
    registry.unregister("cli-p")
    for name in ("nb_cli_plugin", "nb_other_plugin", "nb_broken_plugin"):
        sys.modules.pop(name, None)
        sys.modules.pop(f"needlebot_plugin_{name}", None)
    sys.modules.pop("needlebot_plugin_my_controller", None)
    plugins._LOADED.clear()


def _main(capsys: pytest.CaptureFixture, args: list[str]) -> tuple[int, str]:
    from needlebot.cli import main

    rc = main(args)
    return rc, capsys.readouterr().err


def test_without_the_plugin_the_controller_is_unknown(in_process, capsys) -> None:
    rc, err = _main(capsys, REACH)
    assert rc == 2
    assert "unknown controller 'cli-p'" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize(
    ("setting", "words"),
    [
        ("kpp=0.8", "unknown key 'kpp' (did you mean 'kp'?)"),
        ("kp=1e9", "kp = 1000000000.0 is outside 0..10"),
        ("kp=fast", "'kp' must be a float, got string 'fast'"),
    ],
)
def test_a_bad_plugin_setting_is_one_line_exit_2(in_process, capsys, setting, words) -> None:
    rc, err = _main(capsys, ["--plugin", "nb_cli_plugin", *REACH, "--set", setting])
    assert rc == 2, err
    assert len(err.splitlines()) == 1, err
    assert words in err and err.startswith("needlebot reach: error: --set"), err


def test_a_builtin_setting_through_set_is_checked(in_process, capsys) -> None:
    rc, err = _main(
        capsys, ["reach", "--controller", "pid", "--tip-mm", "1,1,-50", "--set", "kpp=1"]
    )
    assert rc == 2 and "unknown key 'kpp' (did you mean 'kp'?)" in err, err
    rc, err = _main(capsys, ["reach", "--controller", "pid", "--tip-mm", "1,1,-50", "--set", "kp"])
    assert rc == 2 and "--set needs KEY=VALUE, got 'kp'" in err, err


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--plugin", "nb_no_such_plugin"], "plug-in 'nb_no_such_plugin' not found"),
        (["--plugin", "nb_broken_plugin"], "failed to import: RuntimeError: no licence"),
        (["--plugin", "no_such_file.py"], "plug-in 'no_such_file.py': no such file"),
        (["--plugin"], "--plugin needs a module name"),
    ],
)
def test_a_bad_plugin_is_one_line_exit_2(in_process, capsys, args, words) -> None:
    rc, err = _main(capsys, [*REACH, *args])
    assert rc == 2, err
    assert words in err and len(err.splitlines()) == 1, err


def test_the_readme_plugin_through_the_command_line(in_process, capsys, tmp_path) -> None:
    """The README's example as a ``--plugin`` file: its factory's keywords are its settings."""
    import re

    text = (ROOT / "README.md").read_text()
    section = text[text.index("### Writing your own controller") :]
    code = re.findall(r"```python\n(.*?)```", section, re.S)[0]
    (tmp_path / "my_controller.py").write_text(code)
    plugin = ["--plugin", str(tmp_path / "my_controller.py")]
    reach = ["reach", "--controller", "my-p", "--tip-mm", "1,1,-50"]
    try:
        rc, err = _main(capsys, [*plugin, *reach, "--set", "kpp=0.8"])
        assert rc == 2 and err.strip().endswith("unknown key 'kpp' (did you mean 'kp'?)"), err
        rc, err = _main(capsys, [*plugin, *reach, "--set", "kp=20", "--duration-s", "0.05"])
        assert rc == 2 and "refused its settings: kp = 20 is outside 0..10" in err, err
        assert len(err.splitlines()) == 1
    finally:
        from needlebot.controllers import registry

        registry.unregister("my-p")


@pytest.mark.slow
def test_a_worker_process_sees_the_plugin(plugin_dir: Path, tmp_path: Path) -> None:
    script = tmp_path / "pool_script.py"
    script.write_text(POOL_SCRIPT)
    for mode, expected in (("load", "True"), ("none", "False")):
        proc = subprocess.run(
            [sys.executable, str(script), mode],
            env=_env(plugin_dir),
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.strip() == expected


@pytest.mark.slow
def test_an_experiment_runs_a_plugin_in_its_workers(plugin_dir: Path, tmp_path: Path) -> None:
    """Two cases on two worker processes: each worker imports the plug-in the parent was given."""
    exp = tmp_path / "plug.toml"
    exp.write_text(
        'name = "plug"\ndelays_ms = [0, 10]\njobs = 2\n[loop]\nduration_s = 0.3\n'
        '[video]\nenabled = false\n[[controllers]]\nlabel = "cli-p"\nsettings = { kp = 0.3 }\n'
    )
    out = tmp_path / "out"
    proc = _needlebot(
        [
            "--plugin",
            str(plugin_dir / "nb_cli_plugin.py"),
            "experiment",
            str(exp),
            "--out",
            str(out),
            "--jobs",
            "2",
            "--quiet",
        ],
        _env(plugin_dir),
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    results = json.loads((out / "results.json").read_text())
    assert len(results["cases"]) == 2


def test_plugin_names_from_the_environment_and_the_line() -> None:
    assert plugins.names_from_env("a.b: c ,d,,") == ["a.b", "c", "d"]
    assert plugins.names_from_env("") == []
    rest, names = plugins.take_plugin_args(
        ["--plugin", "x", "reach", "--plugin=y.z", "--tip-mm", "1,2,3", "--", "--plugin"]
    )
    assert names == ["x", "y.z"]
    assert rest == ["reach", "--tip-mm", "1,2,3", "--", "--plugin"]


def test_loaded_plugins_are_recorded_for_the_workers(in_process, plugin_dir, monkeypatch) -> None:
    monkeypatch.chdir(plugin_dir)
    assert plugins.load_plugins(["nb_other_plugin", "./nb_cli_plugin.py", "nb_other_plugin"]) == [
        "nb_other_plugin",
        "./nb_cli_plugin.py",
    ]
    # a file by its absolute path: a worker process may start elsewhere
    assert plugins.loaded() == ("nb_other_plugin", str(plugin_dir / "nb_cli_plugin.py"))
    plugins.load_plugin(str(plugin_dir / "nb_cli_plugin.py"))  # imported once per process
    assert plugins.loaded() == ("nb_other_plugin", str(plugin_dir / "nb_cli_plugin.py"))
