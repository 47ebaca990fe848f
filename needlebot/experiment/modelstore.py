"""Identify the plant, or reuse a model identified before: the only identification path.

A store folder holds ``model.json``, ``identification.json`` (``{"key", "summary"}``) and the
figures of :data:`needlebot.identification.figures.FIGURE_FILES` (paper Figs. 6 and 7), every
file written atomically. The key is a hash of everything the identification depends on; a folder
whose key differs, or whose files cannot be read, is identified again (a damaged file is named in a
warning). ``needlebot reach`` and the bench keep one store per plant in the user cache
(:func:`cache_dir`); an experiment keeps its own in ``<out>/identification``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from needlebot.core import atomic
from needlebot.core.config import stable_hash, to_dict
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


def _warn(log: Log, path: Path, exc: BaseException) -> None:
    log(f"warning: cannot read {path} ({type(exc).__name__}: {exc}); identifying again")


def load_stored(folder: Path, key: str, log: Log) -> tuple[PlantModel, dict] | None:
    """The stored (model, summary) in ``folder`` for ``key``, or None (absent, other key, or
    damaged: then a warning names the file)."""
    summary_path = folder / SUMMARY_FILE
    model_path = folder / MODEL_FILE
    if not summary_path.exists():
        return None
    try:
        stored = json.loads(summary_path.read_text(encoding="utf-8"))
        if not isinstance(stored, dict) or not isinstance(stored.get("summary"), dict):
            raise ValueError("not an identification record")
    except (OSError, ValueError) as exc:
        _warn(log, summary_path, exc)
        return None
    if stored.get("key") != key:
        return None
    try:
        model = PlantModel.from_dict(json.loads(model_path.read_text(encoding="utf-8")))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        _warn(log, model_path, exc)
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
    atomic.write_json(files["details"], {"key": key, "summary": summary})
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
    if resume:
        stored = load_stored(folder, key, log)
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
    cache, keyed by everything the identification depends on."""
    model, _, _ = identify(cfg, cache_dir(identification_key(cfg)), log=log)
    return model
