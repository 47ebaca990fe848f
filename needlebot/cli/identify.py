"""``needlebot identify``: identify the four axes' ARX models on the physics plant (paper §3.1,
§5.1), print the orders, parameters and validation fits, write ``model.json``,
``identification.json`` and the figures (the files of the one identification path,
:mod:`needlebot.experiment.modelstore`)."""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from typing import TYPE_CHECKING

from needlebot.core.limits import MAX_DURATION_S

if TYPE_CHECKING:
    import numpy as np

    from needlebot.identification.pipeline import IdentificationResult

#: Shortest identification experiment (s): a shorter record leaves too few estimation samples
#: for the order search.
MIN_DURATION_S = 5.0

DEFAULT_OUT = "results/identify"
#: The excitation kinds and IdentificationParams' defaults, repeated here so that the parser
#: imports nothing heavy (a test checks that they agree with the identification's).
SIGNAL_KINDS: tuple[str, ...] = ("prbs", "multisine", "sine")
DEFAULT_SIGNAL = "prbs"
DEFAULT_DURATION_S = 40.0


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "identify",
        help="identify the axes' ARX models on the physics plant, write model.json + figures",
    )
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--seed", type=int, default=0, help="excitation and encoder-noise seed")
    p.add_argument(
        "--signal",
        choices=SIGNAL_KINDS,
        default=DEFAULT_SIGNAL,
        help="excitation signal (default %(default)s)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION_S,
        metavar="S",
        help="experiment length in s (default %(default)s)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run)
    return p


def _fmt(values: np.ndarray, scale: float = 1.0) -> str:
    return "[" + ", ".join(f"{v * scale:+.5g}" for v in values) + "]"


def _print_report(result: IdentificationResult, files: dict[str, str], wall_s: float) -> None:
    import numpy as np

    p = result.params
    n_val = result.data.n_samples - result.split
    print(
        f"identification on the MuJoCo plant: {p.signal}, {p.duration_s:g} s at Ts = {p.ts_s:g} s "
        f"({result.split} estimation + {n_val} held-out samples), seed {p.seed}"
    )
    for ax in result.axes:
        kf, val = ax.kalman, ax.validation
        print(
            f"{ax.name}: na={ax.na} nb={ax.nb} nk={ax.nk}  (order by DR {ax.order_dr}, "
            f"AIC {ax.order_aic}, FPE {ax.order_fpe}, validation {ax.order_validation})"
        )
        print(
            f"    a = {_fmt(kf.a)}   b = {_fmt(kf.b, 1e3)} mm/rad   "
            f"static gain {kf.static_gain * 1e3:.5f} mm/rad"
        )
        print(
            f"    held-out: simulation fit {val.fit_percent:.2f} %, one-step rms "
            f"{val.one_step_rms * 1e6:.2f} um, residual acf inside 95% band "
            f"{val.acf_inside:.0%}; least squares fit {ax.validation_ls.fit_percent:.2f} %, "
            f"max |KF - LS| / |LS| {ax.kalman_ls_difference:.2%}"
        )
        dr = ax.dr
        line = f"    DR test: log10 DR(n) = {_fmt(np.log10(dr.ratio))}; cond H*(2) {dr.cond[1]:.3g}"
        if ax.sine_dr is not None:
            line += (
                f" vs plain sine {ax.sine_dr.cond[1]:.3g}; input cond H*(3) "
                f"{dr.input_cond[2]:.3g} vs sine {ax.sine_dr.input_cond[2]:.3g}"
            )
        print(line)
    for name, path in files.items():
        print(f"wrote {name}: {path}")
    print(f"wall time {wall_s:.1f} s")


def run(args: argparse.Namespace) -> int:
    from needlebot.core.errors import UserError
    from needlebot.core.outputs import check_output_dir

    if not (math.isfinite(args.duration) and MIN_DURATION_S <= args.duration <= MAX_DURATION_S):
        raise UserError(
            f"--duration must be in [{MIN_DURATION_S:g}, {MAX_DURATION_S:g}] s (a shorter "
            f"record has too few samples for the ARX order search), got {args.duration:g}"
        )
    if args.seed < 0:
        raise UserError(f"--seed must be a non-negative integer, got {args.seed}")
    out = check_output_dir(args.out, "--out")
    from needlebot.experiment.modelstore import MODEL_FILE, SUMMARY_FILE, ModelInputs, identify
    from needlebot.identification.figures import FIGURE_FILES
    from needlebot.identification.pipeline import IdentificationParams

    t0 = time.perf_counter()
    try:
        params = replace(
            IdentificationParams(), seed=0, signal=args.signal, duration_s=args.duration
        )
    except ValueError as exc:
        raise UserError(f"--duration/--signal: {exc}") from None
    # the excitation seed is offset by the plant seed: seed 0 + --seed, as the noise
    inputs = ModelInputs(identification=params, seed=args.seed)
    _, _, result = identify(inputs, out, resume=False, log=lambda msg: None)
    assert result is not None  # resume=False always identifies
    files = {
        "model": str(out / MODEL_FILE),
        "details": str(out / SUMMARY_FILE),
        "convergence": str(out / FIGURE_FILES["convergence"]),
        "validation": str(out / FIGURE_FILES["validation"]),
    }
    wall_s = time.perf_counter() - t0
    if args.json:
        summary = {
            "axes": {
                ax.name: {
                    "na": ax.na,
                    "nb": ax.nb,
                    "nk": ax.nk,
                    "orders": {
                        "dr": ax.order_dr,
                        "aic": ax.order_aic,
                        "fpe": ax.order_fpe,
                        "validation": ax.order_validation,
                    },
                    "a": ax.kalman.a.tolist(),
                    "b_m_per_rad": ax.kalman.b.tolist(),
                    "fit_percent": ax.validation.fit_percent,
                    "fit_percent_least_squares": ax.validation_ls.fit_percent,
                    "one_step_rms_m": ax.validation.one_step_rms,
                    "residual_acf_inside": ax.validation.acf_inside,
                    "dr_cond": ax.dr.cond.tolist(),
                    "sine_dr_cond": None if ax.sine_dr is None else ax.sine_dr.cond.tolist(),
                }
                for ax in result.axes
            },
            "files": files,
            "wall_time_s": wall_s,
        }
        print(json.dumps(summary))
    else:
        _print_report(result, files, wall_s)
    return 0
