"""Experiments: a TOML definition -> identification -> tuned controllers -> runs -> report.

- :mod:`~needlebot.experiment.spec`: the file's schema and its cases.
- :mod:`~needlebot.experiment.assemble`: plant + context + controller + reference of one case.
- :mod:`~needlebot.experiment.result`: the typed result of a case.
- :mod:`~needlebot.experiment.modelstore`: identify or reuse (the one identification path).
- :mod:`~needlebot.experiment.tuning`: tuning a controller's declared search space.
- :mod:`~needlebot.experiment.validate`: the whole experiment checked before any work.
- :mod:`~needlebot.experiment.run`: orchestration (lock, resume, workers).
- :mod:`~needlebot.experiment.report`, :mod:`~needlebot.experiment.paper`: the report; the
  one module that knows the paper.
- :mod:`~needlebot.experiment.video`: the video of selected cases.

Every case of an experiment sees the same noise realisation (the plant and loop are seeded from
the experiment's ``seed``), so the rows differ only by controller and delay, and a rerun
reproduces ``results.json`` exactly.
"""

from needlebot.experiment.assemble import (
    CaseSetup,
    case_reference,
    case_setup,
    make_context,
    make_plant,
    run_case,
    run_setup,
)
from needlebot.experiment.modelstore import cached_model, identification_key, identify
from needlebot.experiment.result import CaseResult
from needlebot.experiment.run import ExperimentOutcome, needs_model, run_experiment
from needlebot.experiment.spec import (
    Case,
    ControllerSpec,
    ExperimentConfig,
    ReferenceSpec,
    VideoSpec,
    cases,
    load_experiment,
)

__all__ = [
    "Case",
    "CaseResult",
    "CaseSetup",
    "ControllerSpec",
    "ExperimentConfig",
    "ExperimentOutcome",
    "ReferenceSpec",
    "VideoSpec",
    "cached_model",
    "case_reference",
    "case_setup",
    "cases",
    "identification_key",
    "identify",
    "load_experiment",
    "make_context",
    "make_plant",
    "needs_model",
    "run_case",
    "run_experiment",
    "run_setup",
]
