"""The wheel carries the robot model and the shipped experiments (needlebot/_data/), and
needlebot.core.resources finds them, in a checkout or an installed wheel, from any folder."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from needlebot.core import resources
from needlebot.core.errors import RunError, UserError

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel built from this checkout (hatchling from the dev extra, no network)."""
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
        + ["--disable-pip-version-check", "-w", str(out), str(REPO)],
        check=True,
        capture_output=True,
    )
    (path,) = out.glob("needlebot-*.whl")
    return path


def _mesh_files(xml: Path) -> list[str]:
    """Mesh files the MJCF names, relative to its folder (through <compiler meshdir>)."""
    root = ET.parse(xml).getroot()
    compiler = root.find("compiler")
    meshdir = compiler.get("meshdir", "") if compiler is not None else ""
    return [str(Path(meshdir, m.get("file", ""))) for m in root.iter("mesh") if m.get("file")]


def test_wheel_carries_model_meshes_and_experiments(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "needlebot/_data/models/needlebot.xml" in names
    meshes = _mesh_files(REPO / "models" / "needlebot.xml")
    assert meshes, "the model names no mesh files"
    for mesh in meshes:
        assert f"needlebot/_data/models/{mesh}" in names
    tomls = sorted(p.name for p in (REPO / "experiments").glob("*.toml"))
    assert "paper_table1.toml" in tomls
    for toml in tomls:
        assert f"needlebot/_data/experiments/{toml}" in names
    # the top-level folders are the source, not packages of their own in site-packages
    assert not any(n.startswith(("models/", "experiments/")) for n in names)


def test_unpacked_wheel_finds_its_files_from_another_folder(wheel: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    probe = (
        "import mujoco\n"
        "from needlebot.core import resources\n"
        "m = resources.model_file()\n"
        "e = resources.experiment_file('paper_table1')\n"
        "mujoco.MjModel.from_xml_path(str(m))\n"
        "print(m); print(e); print(','.join(resources.shipped_experiments()))\n"
        "print(','.join(resources.shipped_tunings()))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(site)}
    done = subprocess.run(
        [sys.executable, "-c", probe],
        cwd=elsewhere,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    model, experiment, shipped, tunings = done.stdout.splitlines()
    data = site / "needlebot" / "_data"
    assert Path(model) == data / "models" / "needlebot.xml"
    assert Path(experiment) == data / "experiments" / "paper_table1.toml"
    every = sorted(p.stem for p in (REPO / "experiments").glob("*.toml"))
    assert sorted(shipped.split(",") + tunings.split(",")) == every
    assert "paper_table1" in shipped and "tune_pid" in tunings


def test_experiment_file_by_name_and_by_path(tmp_path: Path) -> None:
    shipped = resources.experiment_file("paper_table1")
    assert shipped.name == "paper_table1.toml" and shipped.is_file()
    assert resources.experiment_file("paper_table1.toml") == shipped
    own = tmp_path / "paper_table1.toml"
    own.write_text("name = 'mine'\n")
    assert resources.experiment_file(own) == own  # an existing path wins over a shipped name


@pytest.mark.parametrize("bad", ["paper_tabel1", "sub/paper_table1", "paper_table1.json"])
def test_unknown_experiment_lists_the_shipped_ones(bad: str) -> None:
    with pytest.raises(UserError) as err:
        resources.experiment_file(bad)
    message = str(err.value)
    assert bad in message
    for name in resources.shipped_experiments():
        assert name in message


def test_folder_is_not_an_experiment_file(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="is a folder"):
        resources.experiment_file(tmp_path)


def test_model_file() -> None:
    assert resources.model_file() == REPO / "models" / "needlebot.xml"
    with pytest.raises(RunError, match="missing"):
        resources.model_file("no_such_model.xml")
