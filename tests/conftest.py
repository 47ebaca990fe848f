"""Shared fixtures and marks.

Marks (registered once, in pyproject.toml's ``[tool.pytest.ini_options]``): ``slow`` (a test
over a few seconds; deselect with ``-m "not slow"``), ``gl`` (needs a headless OpenGL back end;
the ``gl_backend`` fixture skips without one, and fails under CI).

Hypothesis runs under the ``needlebot`` profile registered here: few examples (the properties
are cheap to state but the suite must stay fast on a shared machine), no deadline (a shared
machine's timing is not the code's), derandomized under CI so that a run is repeatable.
``HYPOTHESIS_PROFILE=thorough`` tries many more examples.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from needlebot.experiment.modelstore import CACHE_ENV
from needlebot.identification.arx import ARXModel, PlantModel
from needlebot.plant import PlantParams
from tests.daskprocs import dask_processes

#: Control period of the surrogate models (s).
SURROGATE_TS_S = 0.01


settings.register_profile(
    "needlebot",
    max_examples=40,
    deadline=None,
    derandomize=bool(os.environ.get("CI")),
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("thorough", max_examples=1000, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "needlebot"))


def surrogate_axis(gain: float, poles: tuple[float, float] = (0.3, 0.1), nk: int = 1) -> ARXModel:
    """A 2nd-order ARX axis with poles ``poles`` and static gain ``gain`` (m/rad)."""
    a = np.array([-(poles[0] + poles[1]), poles[0] * poles[1]])
    return ARXModel(a=a, b=np.array([gain * (1 + a.sum())]), nk=nk, ts_s=SURROGATE_TS_S)


def surrogate_plant_model(gain: float | None = None, **kw: object) -> PlantModel:
    """Four identical surrogate axes (default gain: the plant's m per rad), so that tests need
    no identification run."""
    g = PlantParams().m_per_rad if gain is None else gain
    return PlantModel(axes=tuple(surrogate_axis(g, **kw) for _ in range(4)), ts_s=SURROGATE_TS_S)  # type: ignore[arg-type]


@pytest.fixture()
def surrogate_model() -> PlantModel:
    return surrogate_plant_model()


@pytest.fixture(scope="session")
def gl_backend() -> str:
    """The GL back end; skips only when the machine has none, and never under CI."""
    from needlebot import render

    try:
        return render.select_backend()
    except render.GLBackendError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"CI must provide a GL backend for headless rendering: {exc}")
        pytest.skip(f"no OpenGL backend for headless rendering on this machine: {exc}")


@pytest.fixture()
def model_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    """Identified models go to a per-session temporary cache, never to the home directory."""
    path = tmp_path_factory.getbasetemp() / "needlebot-cache"
    monkeypatch.setenv(CACHE_ENV, str(path))
    return path


@pytest.fixture(scope="module")
def dask_cluster() -> Iterator[tuple[str, dict]]:
    """(scheduler address, {worker name: process}): a `dask scheduler` and two single-threaded
    `dask worker` processes (w1, w2) on 127.0.0.1, for the tests of one module."""
    with dask_processes() as found:
        yield found
