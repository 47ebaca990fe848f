"""Identify the plant, or reuse a model identified before: the only identification path.

A store folder holds ``model.json``, ``identification.json`` (``{"key", "code", "summary"}``)
and the figures of :data:`needlebot.identification.figures.FIGURE_FILES` (paper Figs. 6 and 7),
every file written atomically. The key is a hash of everything the identification's settings
say; ``code`` the :func:`~needlebot.core.fingerprint.code_fingerprint` of the code that
identified it. A folder whose key differs, or whose files cannot be read, is identified again (a
damaged file is named in a warning), and so is one identified by other code (one line says
so). ``needlebot reach`` and the bench keep one store per plant in the user cache
(:func:`cache_dir`); an experiment keeps its own in ``<out>/identification``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from needlebot.core import atomic
from needlebot.core.config import stable_hash, to_dict
from needlebot.core.errors import UserError
from needlebot.core.fingerprint import WHAT_DIFFERS, code_fingerprint
from needlebot.core.outputs import check_output_dir
from needlebot.experiment.spec import ExperimentConfig
from needlebot.identification.arx import PlantModel
from needlebot.identification.figures import save_figures
from needlebot.identification.pipeline import (
    IdentificationParams,
    IdentificationResult,
    identify_plant,
)
from needlebot.kinematics import Geometry
from needlebot.plant import Plant, PlantParams, SensorParams

#: Environment variable overriding the cache folder.
CACHE_ENV = "NEEDLEBOT_CACHE_DIR"
MODEL_FILE = "model.json"
SUMMARY_FILE = "identification.json"

Log = Callable[[str], None]


@dataclass(frozen=True)
class ModelInputs:
    """Everything an identified model depends on.

    Attributes:
        plant, sensors, geometry: the physics plant identified.
        identification: the identification settings; its seed is offset by ``seed``.
        seed: seeds the plant's sensor noise (and offsets the excitation's seed).
    """

    plant: PlantParams = dataclasses.field(default_factory=PlantParams)
    sensors: SensorParams = dataclasses.field(default_factory=SensorParams)
    geometry: Geometry = dataclasses.field(default_factory=Geometry)
    identification: IdentificationParams = dataclasses.field(default_factory=IdentificationParams)
    seed: int = 0

    @classmethod
    def of(cls, cfg: ExperimentConfig | ModelInputs) -> ModelInputs:
        if isinstance(cfg, ModelInputs):
            return cfg
        return cls(cfg.plant, cfg.sensors, cfg.geometry, cfg.identification, cfg.seed)

    def key(self) -> str:
        return stable_hash(
            {
                "plant": to_dict(self.plant),
                "sensors": to_dict(self.sensors),
                "geometry": to_dict(self.geometry),
                "identification": to_dict(self.identification),
                "seed": self.seed,
            }
        )

    def make_plant(self) -> Plant:
        return Plant(
            params=self.plant, geometry=self.geometry, sensors=self.sensors, seed=self.seed
        )


def identification_key(cfg: ExperimentConfig | ModelInputs) -> str:
    """Hash of everything the identified model depends on."""
    return ModelInputs.of(cfg).key()


def cache_root() -> Path:
    """``$NEEDLEBOT_CACHE_DIR``, else ``$XDG_CACHE_HOME/needlebot``, else ``~/.cache/needlebot``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "needlebot"


def cache_dir(key: str) -> Path:
    """The cache folder of one plant configuration (``key``: :func:`identification_key`)."""
    return cache_root() / "models" / key[:16]


#: A stored axis whose static gain is off the plant's lead-screw ratio by more than this factor
#: is not a model of this plant (a damaged or edited file).
MAX_GAIN_FACTOR = 10.0


def warn(msg: str) -> None:
    """A warning: on stderr, so that stdout keeps only the command's results."""
    print(msg, file=sys.stderr)


def _warn(path: Path, exc: BaseException) -> None:
    warn(f"warning: cannot use {path} ({type(exc).__name__}: {exc}); identifying again")


def model_problem(model: PlantModel, m_per_rad: float | None = None) -> str | None:
    """Why a stored ``model`` cannot drive a controller (an unstable pole, a gain far from the
    plant's ``m_per_rad``, m/rad), or None when it can."""
    if len(model.axes) != 4:
        return f"{len(model.axes)} axes, not 4"
    for i, ax in enumerate(model.axes):
        poles = np.roots(np.concatenate([[1.0], ax.a])) if ax.na else np.zeros(0)
        if poles.size and np.max(np.abs(poles)) >= 1.0:
            return f"axis {i}: unstable pole |z| = {np.max(np.abs(poles)):.3g} >= 1"
        gain = ax.static_gain
        if m_per_rad is not None and not (
            np.isfinite(gain) and 1 / MAX_GAIN_FACTOR <= gain / m_per_rad <= MAX_GAIN_FACTOR
        ):
            return (
                f"axis {i}: static gain {gain:.3g} m/rad is not within a factor "
                f"{MAX_GAIN_FACTOR:g} of the plant's {m_per_rad:.3g} m/rad"
            )
    return None


def load_stored(
    folder: Path, key: str, log: Log, m_per_rad: float | None = None
) -> tuple[PlantModel, dict] | None:
    """The stored (model, summary) in ``folder`` for ``key``, or None (absent, other key, or
    damaged or unusable, see :func:`model_problem`: then a warning on stderr names the file;
    or identified by other code: then one line to ``log`` says so). ``m_per_rad``: the plant's
    lead-screw ratio (m/rad) the model's gains are checked against."""
    summary_path = folder / SUMMARY_FILE
    model_path = folder / MODEL_FILE
    if not summary_path.exists():
        return None
    try:
        stored = json.loads(summary_path.read_text(encoding="utf-8"))
        if not isinstance(stored, dict) or not isinstance(stored.get("summary"), dict):
            raise ValueError("not an identification record")
    except (OSError, ValueError) as exc:
        _warn(summary_path, exc)
        return None
    if stored.get("key") != key:
        return None
    if stored.get("code") != code_fingerprint():
        log(
            f"identification: the model stored in {folder} was identified by other code "
            f"({WHAT_DIFFERS}): identifying again"
        )
        return None
    try:
        model = PlantModel.from_dict(json.loads(model_path.read_text(encoding="utf-8")))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        _warn(model_path, exc)
        return None
    problem = model_problem(model, m_per_rad)
    if problem is not None:
        _warn(model_path, ValueError(f"not a usable model: {problem}"))
        return None
    return model, stored["summary"]


def write_identification(result: IdentificationResult, folder: Path, key: str) -> dict[str, Path]:
    """Write the model, its summary and the figures of ``result`` into ``folder`` atomically;
    the summary last, so its presence marks a complete store. Returns {name: path}."""
    folder.mkdir(parents=True, exist_ok=True)
    files = {"model": folder / MODEL_FILE, "details": folder / SUMMARY_FILE}
    summary = result.to_dict()
    summary.pop("wall_time_s", None)  # timing is not part of the deterministic record
    files.update(save_figures(result, folder))
    atomic.write_json(files["model"], result.model.to_dict())
    atomic.write_json(
        files["details"], {"key": key, "code": code_fingerprint(), "summary": summary}
    )
    return files


def identify(
    cfg: ExperimentConfig | ModelInputs,
    folder: Path,
    resume: bool = True,
    log: Log = print,
) -> tuple[PlantModel, dict[str, Any], IdentificationResult | None]:
    """Identify the plant into ``folder`` (or reuse it when its inputs are unchanged).

    Returns (PlantModel, summary dict, IdentificationResult or None when reused).
    """
    inputs = ModelInputs.of(cfg)
    folder = Path(folder)
    key = inputs.key()
    code_fingerprint()  # of the sources now, before identifying (cached for the record)
    if resume:
        stored = load_stored(folder, key, log, inputs.plant.m_per_rad)
        if stored is not None:
            log("identification: reusing the model identified before (same plant and settings)")
            return stored[0], stored[1], None
    log("identification: exciting the four axes and fitting ARX models ...")
    params = dataclasses.replace(
        inputs.identification, seed=inputs.identification.seed + inputs.seed
    )
    result = identify_plant(inputs.make_plant, params)
    write_identification(result, folder, key)
    for ax in result.axes:
        log(
            f"  {ax.name}: na={ax.kalman.na} nb={ax.kalman.nb} nk={ax.kalman.nk} "
            f"held-out fit {ax.validation.fit_percent:.1f} %"
        )
    summary = result.to_dict()
    summary.pop("wall_time_s", None)
    return result.model, summary, result


def cached_model(cfg: ExperimentConfig | ModelInputs, log: Log = print) -> PlantModel:
    """The identified model of ``cfg``'s plant, identified once and then reused from the user
    cache, keyed by everything the identification depends on. A cache that cannot be written
    (a file in the way, a read-only folder) is skipped with a warning on stderr."""
    folder = cache_dir(identification_key(cfg))
    try:
        check_output_dir(folder, f"the model cache (${CACHE_ENV})")
    except UserError as exc:
        inputs = ModelInputs.of(cfg)
        if folder.is_dir():  # a read-only cache may still hold the model
            stored = load_stored(folder, inputs.key(), log, inputs.plant.m_per_rad)
            if stored is not None:
                return stored[0]
        warn(f"warning: {exc}; identifying without a cache")
        with tempfile.TemporaryDirectory(prefix="needlebot-model-") as tmp:
            model, _, _ = identify(cfg, Path(tmp), resume=False, log=log)
        return model
    model, _, _ = identify(cfg, folder, log=log)
    return model
