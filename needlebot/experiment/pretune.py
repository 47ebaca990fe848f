"""Tune an experiment's controllers marked ``tune = true`` before the runs, with the tuning
layer (:mod:`needlebot.tuning`, Optuna): one study per controller over the search space the
controller declares (``registry.info(name).search_space``), on the experiment's own plant,
loop, reference and seed at the delays of its ``[controllers.tuning]`` table (delay 0 unless
it says otherwise).

The study runs with one worker and a seeded sampler, so it is deterministic; it lives in
``<out>/tuning/<label>/`` (Optuna's journal file, study.json, best.toml, plots), so a rerun into
the same folder reuses the trials already run and an interrupted one runs only the missing
ones. Its ``code.json`` holds the :func:`~needlebot.core.fingerprint.code_fingerprint` of the
needlebot that runs its trials (written before the first): a study run by other code is started
again, one line saying so. ``<out>/tuning.json`` holds, per controller, the settings used, the
study's summary and the baseline (the controller's default settings on the same objective).
The best trial's settings are used when they beat the defaults, else the defaults.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from needlebot.controllers import registry
from needlebot.core import atomic
from needlebot.core.errors import UserError
from needlebot.core.fingerprint import WHAT_DIFFERS, code_fingerprint
from needlebot.experiment.spec import ControllerSpec, ExperimentConfig
from needlebot.identification.arx import PlantModel

if TYPE_CHECKING:
    from needlebot.tuning.definition import TuningDefinition

TUNING_FILE = "tuning.json"
#: Folder of the studies in the output folder, one sub-folder per tuned controller.
TUNING_DIR = "tuning"
#: In a study's folder: the code fingerprint of the needlebot that runs its trials.
CODE_FILE = "code.json"


def tunable_info(spec: ControllerSpec) -> registry.ControllerInfo:
    """The registration of a controller marked ``tune``; an error when it declares nothing to
    tune, or when its settings fix a setting that is tuned."""
    info = registry.info(spec.registry_name)
    if not info.search_space or info.settings_type is None:
        raise UserError(
            f"controller {spec.label!r}: tune = true, but controller {spec.registry_name!r} "
            "declares no search space and settings type (registry.register(..., "
            "settings_type=..., search_space=...))"
        )
    both = sorted(set(spec.settings) & set(info.search_space))
    if both:
        raise UserError(
            f"controller {spec.label!r}: settings.{both[0]} is tuned (tune = true searches "
            f"{', '.join(info.search_space)}); remove it from settings or set tune = false"
        )
    return info


def tuning_definition(cfg: ExperimentConfig, spec: ControllerSpec) -> TuningDefinition:
    """The tuning definition of controller ``spec`` of ``cfg`` (marked ``tune``)."""
    # function-level: needlebot.tuning builds its cases with this package's assembly
    from needlebot.tuning.definition import ControllerChoice, Objective, Search, TuningDefinition
    from needlebot.tuning.protocol import experiment_protocol

    info = tunable_info(spec)
    t = spec.tuning
    return TuningDefinition(
        name=spec.label,
        description=f"{spec.label} of experiment {cfg.name}",
        trials=t.trials,
        protocol=experiment_protocol(cfg, t.delays_ms, (cfg.seed,)),
        controller=ControllerChoice(spec.registry_name, spec.label, dict(spec.settings)),
        space=dict(info.search_space),
        objective=Objective(t.metric, t.aggregate),
        search=Search(seed=t.seed),
        source=f"controller {spec.label!r}",
    )


def _for_this_code(folder: Path, log: Callable[[str], None]) -> None:
    """Remove the study in ``folder`` if other code ran its trials (or a needlebot that did not
    record its code), saying so; then record this code as the one running them."""
    path = folder / CODE_FILE
    if folder.is_dir() and any(p.name != CODE_FILE for p in folder.iterdir()):
        try:
            stored = json.loads(path.read_text(encoding="utf-8")).get("code")
        except (OSError, ValueError, AttributeError):
            stored = None
        if stored != code_fingerprint():
            log(f"  the study in {folder} was run by other code ({WHAT_DIFFERS}): tuning again")
            shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True, exist_ok=True)
    atomic.write_json(path, {"code": code_fingerprint()})


def _study(
    defn: TuningDefinition,
    folder: Path,
    model: PlantModel | None,
    resume: bool,
    log: Callable[[str], None],
) -> dict[str, Any]:
    from needlebot.tuning.study import StudyMismatchError
    from needlebot.tuning.tune import TuneOptions
    from needlebot.tuning.tune import tune as run_study

    opts = TuneOptions(out_dir=folder, trials=defn.trials, progress=False, up_to=True)
    if not resume:
        shutil.rmtree(folder, ignore_errors=True)
    _for_this_code(folder, log)
    try:
        return run_study(defn, opts, log, model)
    except StudyMismatchError:
        log(f"  the experiment changed since the study in {folder}: tuning again")
        shutil.rmtree(folder, ignore_errors=True)
        _for_this_code(folder, log)
        return run_study(defn, opts, log, model)


def tune(
    cfg: ExperimentConfig,
    model: PlantModel | None,
    out_dir: Path,
    resume: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, dict]:
    """Tune the controllers marked ``tune`` (see the module docstring).

    Returns {label: the settings found, on top of the controller's own}; writes
    ``out_dir/tuning.json`` and the studies in ``out_dir/tuning/``.
    """
    specs = [s for s in cfg.controllers if s.tune]
    if not specs:
        return {}
    tuned: dict[str, dict] = {}
    record: dict[str, Any] = {}
    for spec in specs:
        defn = tuning_definition(cfg, spec)
        names = ", ".join(defn.space)
        delays = ", ".join(f"{d:g}" for d in spec.tuning.delays_ms)
        log(
            f"tuning {spec.label}: {defn.trials} Optuna trials ({defn.search.sampler}, seed "
            f"{defn.search.seed}) of {names} on this experiment at {delays} ms ..."
        )
        needs = registry.info(spec.registry_name).needs_model
        summary = _study(
            defn, Path(out_dir) / TUNING_DIR / spec.label, model if needs else None, resume, log
        )
        best = summary["best_value"]
        better = best is not None and best < summary["baseline_value"]
        settings = dict(summary["best_params"]) if better else {}
        tuned[spec.label] = settings
        record[spec.label] = {
            "settings": settings,
            "source": "best trial" if better else "defaults (no trial beat them)",
            "objective": summary["objective"],
            "best_value": best,
            "baseline_value": summary["baseline_value"],
            "study": summary,
        }
        shown = ", ".join(f"{n} = {v:.4g}" for n, v in settings.items()) or "the defaults"
        log(
            f"  {spec.label}: {shown} ({summary['objective']}: "
            f"{'none completed' if best is None else format(best, '.5g')}, defaults "
            f"{summary['baseline_value']:.5g}; {summary['n_trials']} trials)"
        )
    atomic.write_json(Path(out_dir) / TUNING_FILE, {"controllers": record})
    return tuned
