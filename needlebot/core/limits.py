"""Every limit on user input, in one place (SI units in the names).

The ranges of single settings are declared next to each setting (dataclass field metadata,
:func:`needlebot.core.checks.bounds`); the figures they share, and the limits of whole runs, are
here.
"""

from __future__ import annotations

#: Longest transport delay accepted for any delay setting: link channels, the loop's constant
#: delays, the playout buffer, the MPC's delay prior (ms).
MAX_DELAY_MS = 1000.0
#: Longest simulated run (a loop's duration or lead-in, an identification record) (s): beyond it
#: the logs would not fit in memory.
MAX_DURATION_S = 3600.0
#: Longest simulated reach of ``needlebot reach`` (s).
MAX_REACH_DURATION_S = 600.0
#: Most samples of one run (duration / Ts).
MAX_SAMPLES = 1_000_000
#: Most cases in one experiment.
MAX_CASES = 10_000
#: Longest MPC prediction horizon (control periods): the condensed matrices grow as Np².
MAX_HORIZON_STEPS = 2000
#: Largest relative spread of a plant parameter in an experiment's mismatch study.
MAX_SPREAD = 0.5
#: Largest force of the tissue model (N).
MAX_FORCE_N = 50.0
#: Largest encoder noise or resolution, and largest imaging noise (m): a tenth of the travel.
MAX_SENSOR_NOISE_M = 1e-3
#: Most tuning trials of one study.
MAX_TRIALS = 10_000
#: Most worker processes.
MAX_JOBS = 256

__all__ = [
    "MAX_CASES",
    "MAX_DELAY_MS",
    "MAX_DURATION_S",
    "MAX_FORCE_N",
    "MAX_HORIZON_STEPS",
    "MAX_JOBS",
    "MAX_REACH_DURATION_S",
    "MAX_SAMPLES",
    "MAX_SENSOR_NOISE_M",
    "MAX_SPREAD",
    "MAX_TRIALS",
]
