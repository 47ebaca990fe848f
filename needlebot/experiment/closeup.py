"""The tip close-up's scale: one for a whole video (every panel, every frame), from the largest
tip error of the cases shown, so that the panels' close-ups compare at sight."""

from __future__ import annotations

import numpy as np

from needlebot.experiment.assemble import CaseSetup, run_setup
from needlebot.experiment.result import CaseResult
from needlebot.jobs.pool import pool_map

#: The close-up's camera distance from the target (m, as ``tip_inset``'s) and its narrowest
#: and widest vertical field of view (deg).
INSET_DISTANCE_M = 0.03
INSET_FOVY_DEG = (45.0, 70.0)


def inset_scale(span_m: float) -> tuple[float, float]:
    """(camera distance m, vertical field of view deg) of a close-up centred on the target that
    keeps a tip up to ``span_m`` (m) from it in view, with a 20 % margin, whichever way it is
    off (a point towards the camera is nearer, so it is seen at a wider angle): one scale for a
    whole video. The camera stays :data:`INSET_DISTANCE_M` away and widens its view up to the
    widest of :data:`INSET_FOVY_DEG`, then moves back."""
    span = max(float(span_m), 1e-4)
    narrow, wide = INSET_FOVY_DEG
    distance = max(INSET_DISTANCE_M, span + 1.2 * span / np.tan(np.radians(wide / 2)))
    fovy = 2 * np.degrees(np.arctan(1.2 * span / (distance - span)))
    return distance, float(np.clip(fovy, narrow, wide))


def tip_span_m(setup: CaseSetup) -> float:
    """The largest 3-D tip error (m) of a case's run (a run without renderers: runs are
    deterministic, so it is the rendered run's)."""
    result, _ = run_setup(setup)
    return float(result.metrics.get("tip_max_mm", 0.0)) * 1e-3


def _span_job(setup: CaseSetup) -> float:
    """Process-pool entry: :func:`tip_span_m`."""
    return tip_span_m(setup)


def video_span_m(setups: list[CaseSetup], results: list[CaseResult] | None, jobs: int = 1) -> float:
    """The span (m) every close-up of a video shows around its target: the largest tip error of
    the shown cases, from the run's ``results`` when they hold every one of them, else from
    runs without renderers (in the process pool)."""
    spans = _logged_spans(setups, results) or pool_map(_span_job, setups, n_workers=jobs)
    return max(spans)


def _logged_spans(setups: list[CaseSetup], results: list[CaseResult] | None) -> list[float]:
    """The largest tip error (m) of each shown case from the run's results (the same runs), or
    [] when one is missing."""
    out = []
    for s in setups:
        match = [
            r
            for r in results or []
            if r.complete
            and (r.controller, r.delay_ms, r.scenario, r.seed)
            == (s.case.label, s.case.delay_ms, s.case.scenario, s.seed)
            and "tip_max_mm" in r.metrics
        ]
        if not match:
            return []
        out.append(match[0].metrics["tip_max_mm"] * 1e-3)
    return out
