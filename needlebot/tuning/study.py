"""Create or resume a study and run its trials in N local worker processes.

:func:`prepare` checks everything before any trial runs (the space against the controller, the
metric, the sampler, the storage, the controller built at the space's corners), identifies the
plant once when the controller needs a model, measures the baseline (the controller's default
settings on the same objective) and creates or loads the study. :func:`run_trials` then runs
``trials`` new trials: in this process for one worker, else in ``workers`` spawned processes
that share the study through its storage and draw trials from one shared budget.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import logging
import queue
import sys
import traceback
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna

from needlebot.controllers import registry
from needlebot.controllers.registry import SearchParam
from needlebot.core.config import stable_hash
from needlebot.core.errors import RunError, UserError
from needlebot.identification.arx import PlantModel
from needlebot.jobs.pool import WorkerPool, shared_context
from needlebot.tuning.definition import Search, TuningDefinition
from needlebot.tuning.interrupt import checkpoint, deferred_interrupts
from needlebot.tuning.objective import (
    CaseFailedError,
    Evaluation,
    TrialObjective,
    evaluate,
    hardest_first,
)
from needlebot.tuning.protocol import (
    CaseRunner,
    ProtocolCase,
    protocol_cases,
    protocol_model,
    protocol_record,
)
from needlebot.tuning.space import (
    check_setting_names,
    corner_settings,
    describe_space,
    resolve_space,
)
from needlebot.tuning.storage import StorageSpec, open_storage

#: Study user attribute holding the hash of the definition the study was created from.
DEFINITION_KEY = "definition_hash"
#: What a trial event carries: (trial number, state name, value or None).
TrialEvent = tuple[int, str, float | None]


@dataclass(frozen=True)
class Prepared:
    """Everything a worker needs (picklable: spawned workers receive it)."""

    definition: TuningDefinition
    space: dict[str, SearchParam]
    storage: StorageSpec
    study_name: str
    model: PlantModel | None
    cases: tuple[ProtocolCase, ...]
    order: tuple[int, ...]
    first_trial: int
    n_finished: int = 0


class StudyMismatchError(UserError):
    """The study in the storage was created from another definition (its trials' values would
    not be comparable)."""


def definition_hash(defn: TuningDefinition, space: dict[str, SearchParam]) -> str:
    """Hash of what a study's trial values depend on (protocol, controller, space, objective)."""
    return stable_hash(
        {
            "protocol": protocol_record(defn.protocol),
            "controller": defn.controller.name,
            "settings": defn.controller.settings,
            "space": describe_space(space),
            "objective": dataclasses.asdict(defn.objective),
        }
    )


def check_sampler(search: Search) -> None:
    """Fail when the sampler's optional dependency is missing."""
    needs = {"cmaes": "cmaes", "gp": "torch"}.get(search.sampler)
    if needs and importlib.util.find_spec(needs) is None:
        raise UserError(
            f"search.sampler = {search.sampler!r} needs the Python package {needs!r}, "
            f"which is not installed (pip install {needs})"
        )


def make_sampler(search: Search, seed: int) -> optuna.samplers.BaseSampler:
    """The definition's sampler, seeded with ``seed``."""
    n = search.startup_trials
    if search.sampler == "tpe":
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=n)
    if search.sampler == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, n_startup_trials=n)
    if search.sampler == "gp":
        return optuna.samplers.GPSampler(seed=seed, n_startup_trials=n)
    if search.sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise UserError(f"unknown sampler {search.sampler!r}; valid: tpe, cmaes, gp, random")


def make_pruner(search: Search) -> optuna.pruners.BasePruner:
    """The Wilcoxon pruner over the cases, or none."""
    if search.pruner == "wilcoxon":
        return optuna.pruners.WilcoxonPruner(p_threshold=search.p_threshold)
    return optuna.pruners.NopPruner()


class _NoInterruptTraceback(logging.Filter):
    """Drop Optuna's "Trial N failed ... KeyboardInterrupt" record and its traceback: an
    interrupt is reported by the command line in one line."""

    def __init__(self) -> None:
        super().__init__()
        self._interrupted: set[str] = set()

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        trial = " ".join(text.split(" ", 2)[:2])  # "Trial N"
        exc = record.exc_info[0] if record.exc_info else None
        if (exc is not None and issubclass(exc, KeyboardInterrupt)) or "KeyboardInterrupt" in text:
            self._interrupted.add(trial)
            return False
        # the second line Optuna logs for the same failed trial
        return not (trial in self._interrupted and "failed with value" in text)


_INTERRUPT_FILTER = _NoInterruptTraceback()


def quiet_optuna() -> None:
    """No per-trial log lines and no experimental-feature warnings (the bar shows progress), and
    no traceback of an interrupted trial."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    optimize_logger = logging.getLogger("optuna.study._optimize")
    if _INTERRUPT_FILTER not in optimize_logger.filters:
        optimize_logger.addFilter(_INTERRUPT_FILTER)


def prepare(
    defn: TuningDefinition,
    storage: StorageSpec,
    study_name: str | None,
    log: Callable[[str], None],
    model: PlantModel | None = None,
) -> tuple[Prepared, Evaluation]:
    """Check the definition, open the study, identify once (unless ``model``, the protocol's
    identified plant, is given), measure the baseline.

    Raises:
        UserError: a bad definition or an unreachable storage (before any trial runs).
        StudyMismatchError: the study exists and was created from another definition.
    """
    quiet_optuna()
    info = registry.info(defn.controller.name)
    space = resolve_space(defn.space, info)
    fixed = dict(defn.controller.settings)
    check_setting_names(fixed, info, what="controller.settings")
    both = sorted(set(space) & set(fixed))
    if both:
        raise UserError(f"setting {both[0]!r} is both in controller.settings and in space")
    check_sampler(defn.search)
    # a database is reached now (an unreachable one fails before any work); the journal file
    # is created only once everything else has been checked, so bad input writes nothing
    store = open_storage(storage) if storage.url is not None else None
    if model is None:
        model = protocol_model(defn.protocol, info.needs_model, log)
    runner = CaseRunner(defn.protocol, defn.controller.name, model)
    runner.check(fixed)
    for corner in corner_settings(space):
        runner.check({**fixed, **corner})
    cases = protocol_cases(defn.protocol)
    try:
        baseline = evaluate(runner, cases, fixed, defn.objective)
    except CaseFailedError as exc:
        raise RunError(f"the baseline (default settings) failed: {exc}") from exc
    name = study_name or defn.name
    study = optuna.create_study(
        storage=store or open_storage(storage),
        study_name=name,
        direction="minimize",
        load_if_exists=True,
    )
    key = definition_hash(defn, space)
    stored = study.user_attrs.get(DEFINITION_KEY)
    if stored is None:
        study.set_user_attr(DEFINITION_KEY, key)
    elif stored != key:
        raise StudyMismatchError(
            f"study {name!r} in {storage.display()} was created from another definition "
            "(protocol, controller, space or objective differ); use another --out or --study"
        )
    prepared = Prepared(
        definition=defn,
        space=space,
        storage=storage,
        study_name=name,
        model=model,
        cases=cases,
        order=hardest_first(cases, baseline),
        first_trial=len(study.trials),
        n_finished=sum(t.state.is_finished() for t in study.trials),
    )
    return prepared, baseline


def worker_seed(prepared: Prepared, index: int) -> int:
    """The sampler seed of worker ``index``: from the definition's seed, the study's size at the
    start of this run (a resumed study does not repeat its first samples) and the worker."""
    seq = np.random.SeedSequence([prepared.definition.search.seed, prepared.first_trial, index])
    return int(seq.generate_state(1)[0])


def run_worker(
    prepared: Prepared,
    index: int,
    claim: Callable[[], bool],
    report: Callable[[TrialEvent], None],
) -> None:
    """Run trials until ``claim()`` says the budget is spent; ``report`` each finished one."""
    study, objective = trial_setup(prepared, index, open_storage(prepared.storage))
    while True:
        checkpoint()  # a requested interrupt, between trials
        if not claim():
            break
        run_one_trial(study, objective, report)


def trial_setup(
    prepared: Prepared, index: int, storage: optuna.storages.BaseStorage
) -> tuple[optuna.Study, TrialObjective]:
    """The study on ``storage`` with worker ``index``'s sampler, and the trials' objective."""
    quiet_optuna()
    defn = prepared.definition
    study = optuna.load_study(
        study_name=prepared.study_name,
        storage=storage,
        sampler=make_sampler(defn.search, worker_seed(prepared, index)),
        pruner=make_pruner(defn.search),
    )
    runner = CaseRunner(defn.protocol, defn.controller.name, prepared.model)
    objective = TrialObjective(
        runner,
        prepared.cases,
        prepared.order,
        prepared.space,
        defn.controller.settings,
        defn.objective,
    )
    return study, objective


def run_one_trial(
    study: optuna.Study, objective: TrialObjective, report: Callable[[TrialEvent], None]
) -> None:
    """One trial of ``study`` (a failed case fails the trial only); ``report`` it once finished.

    Raises:
        KeyboardInterrupt: an interrupt taken at a checkpoint (the trial is marked failed).
    """

    def callback(_study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        report((trial.number, trial.state.name, trial.value))

    study.optimize(
        objective,
        n_trials=1,
        catch=(CaseFailedError,),
        callbacks=[callback],
        gc_after_trial=False,
    )


class _SharedBudget:
    """Trials left to start, shared by the processes of one run. Each worker's first trial is
    reserved for it (the shared count excludes those), so every worker runs at least one trial
    however fast the others are; later trials go to whichever worker asks first."""

    def __init__(self, value: Any) -> None:
        self.value = value
        self.reserved = True

    def claim(self) -> bool:
        if self.reserved:
            self.reserved = False
            return True
        with self.value.get_lock():
            if self.value.value <= 0:
                return False
            self.value.value -= 1
            return True


#: The shared budget and event queue of a pool worker (set by :func:`_init_pool_worker`).
_SHARED: dict[str, Any] = {}


def _init_pool_worker(budget: Any, events: Any) -> None:  # pragma: no cover - in a worker
    _SHARED["budget"], _SHARED["events"] = budget, events


def _pool_worker(prepared: Prepared, index: int) -> None:  # pragma: no cover - in a worker
    events = _SHARED["events"]
    try:
        run_worker(prepared, index, _SharedBudget(_SHARED["budget"]).claim, events.put)
    except BaseException:
        events.put(("crash", index, traceback.format_exc()))
        raise


def run_trials(
    prepared: Prepared,
    trials: int,
    workers: int,
    report: Callable[[TrialEvent], None],
) -> None:
    """Run ``trials`` new trials with ``workers`` workers (at most one per trial): this process
    is worker 0, the others run in the one worker pool (:class:`~needlebot.jobs.pool.WorkerPool`:
    they die with this process, and are stopped on Ctrl-C or SIGTERM); each runs its own first
    trial, then all draw from one budget, so exactly ``trials`` trials start and every worker
    runs one at least."""
    with deferred_interrupts():
        _run_trials(prepared, trials, workers, report)


def _run_trials(
    prepared: Prepared,
    trials: int,
    workers: int,
    report: Callable[[TrialEvent], None],
) -> None:
    workers = min(workers, trials)
    if workers == 1:
        left = [trials]

        def claim() -> bool:
            left[0] -= 1
            return left[0] >= 0

        run_worker(prepared, 0, claim, report)
        return
    ctx = shared_context()
    budget = ctx.Value("i", trials - workers)  # each worker's first trial is its own
    events = ctx.Queue()
    crash: list[str] = []

    def drain(block: bool) -> None:
        while True:
            try:
                event = events.get(timeout=0.2) if block else events.get_nowait()
            except queue.Empty:
                return
            if event[0] == "crash":
                crash.append(f"worker {event[1]} failed:\n{event[2]}")
            else:
                report(event)

    def report_own(event: TrialEvent) -> None:
        report(event)
        drain(block=False)

    with WorkerPool(workers - 1, _init_pool_worker, (budget, events)) as pool:
        futures = [pool.submit(_pool_worker, prepared, i) for i in range(1, workers)]
        run_worker(prepared, 0, _SharedBudget(budget).claim, report_own)
        while not all(f.done() for f in futures):
            checkpoint()
            drain(block=True)
        drain(block=False)
    if crash:
        print(crash[0], file=sys.stderr)
        raise RunError(crash[0].rstrip().splitlines()[-1] + " (traceback above)")
    bad = [f.exception() for f in futures if f.exception() is not None]
    if bad:
        raise RunError(f"a tuning worker process ended early: {bad[0]}")


def load(prepared: Prepared) -> optuna.Study:
    """The study, as its storage has it now."""
    return optuna.load_study(study_name=prepared.study_name, storage=open_storage(prepared.storage))
