"""The paper figures: which case is the headline and how each case is drawn; every listed curve
visible even where curves lie on the reference (each its own colour and marker, markers
staggered in time); the seed named; the travel marked; overlay_authors says who is clipped."""

from pathlib import Path

import numpy as np
import pytest

from needlebot.experiment.figures import (
    headline_label,
    line_styles,
    mark_every,
    paper_figures,
    plotted_series,
)
from needlebot.experiment.result import CaseResult
from needlebot.experiment.spec import Case, load_experiment

PAPER = Path(__file__).resolve().parents[2] / "experiments" / "paper_table1.toml"


def test_headline_is_the_first_main_controller_that_is_no_paper_row():
    cfg = load_experiment(PAPER)
    assert headline_label(cfg) == "mpc-delay-aware"  # mpc-paper reproduces the paper's MPC


def test_headline_thicker_supplementary_dotted_and_no_two_cases_drawn_alike():
    cfg = load_experiment(PAPER)
    labels = [c.label for c in cfg.controllers]
    styles = line_styles(cfg, labels)
    head = styles["mpc-delay-aware"]
    others = [v for k, v in styles.items() if k != "mpc-delay-aware"]
    assert all(head["lw"] > o["lw"] for o in others) and head["ls"] == "-"
    assert styles["mpc-delay-aware-cold"]["ls"] == ":"  # supplementary
    assert len({v["color"] for v in styles.values()}) == len(labels)
    assert len({v["marker"] for v in styles.values()}) == len(labels)


def test_markers_of_curves_on_top_of_each_other_never_coincide():
    t = np.arange(1001) * 0.01
    marks = [set(mark_every(t, k, 7)) for k in range(7)]
    assert all(len(m) == 10 for m in marks)  # one a second over the 10 s
    for i in range(7):
        for j in range(i + 1, 7):
            assert not marks[i] & marks[j]


def _run_arrays(t, ya_m):
    ref = np.zeros((len(t), 4))
    ref[:, 1] = 0.0185 * np.sin(2 * t)
    blocks = ref.copy()
    blocks[:, 1] = ya_m
    tip = np.zeros((len(t), 3))
    tip[:, 2] = -0.05
    return {"t_s": t, "reference_m": ref, "blocks_m": blocks, "tip_m": tip}


def _near(img, hex_colour, tol=40):
    rgb = np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)])
    return int((np.abs(img[..., :3].astype(int) - rgb).sum(axis=2) < tol).sum())


@pytest.mark.slow
def test_every_curve_shows_where_three_of_them_lie_on_the_reference(tmp_path):
    import matplotlib.image

    cfg = load_experiment(PAPER)
    t = np.arange(1001) * 0.01
    sine = 0.0185 * np.sin(2 * t)
    # the headline and two others track exactly, the paper's MPC lags
    runs = {
        "mpc-delay-aware": sine,
        "mpc": sine,
        "open-loop": sine,
        "mpc-paper": 0.0185 * np.sin(2 * (t - 0.25)),
    }
    cases = [Case(label, 250.0) for label in runs]
    results = [
        CaseResult(label, label, 250.0, None, len(t), seed=cfg.case_seeds[0]) for label in runs
    ]
    arrays = [_run_arrays(t, ya) for ya in runs.values()]
    files = paper_figures(cfg, tmp_path, cases, results, arrays, None)
    img = (matplotlib.image.imread(files["fig8"]) * 255).astype(np.uint8)
    styles = line_styles(cfg, list(runs))
    for label in runs:
        assert _near(img, styles[label]["color"]) > 150, label  # its line or its markers show
    assert {"fig8", "fig9", "fig10"} <= set(files)


def test_overlay_says_our_pid_stops_at_the_travel(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from needlebot.experiment.figures import authors_overlay

    cfg = load_experiment(PAPER)
    t = np.arange(101) * 0.1
    path = tmp_path / "runs.npz"
    np.savez(
        path,
        **{
            "d0ms__t_s": t,
            "d0ms__y1_desired_cm": 2.5 * np.sin(t),
            "d0ms__y1_mpc_cm": 2.5 * np.sin(t),
            "d0ms__y1_pid_cm": 2.6 * np.sin(t),
        },
    )
    arrays = _run_arrays(t, np.clip(0.026 * np.sin(t), -0.02, 0.02))
    ours = {("pid-paper", 0.0): plotted_series(cfg, arrays)}
    labels = ["pid-paper"]
    fig = authors_overlay(path, [0.0], labels, ours, line_styles(cfg, labels), None, 2.0, plt)
    texts = [fig._suptitle.get_text()] + [
        tx.get_text() for ax in fig.axes for tx in ax.get_legend().get_texts()
    ]
    plt.close(fig)
    joined = " ".join(texts)
    assert "our PID is clipped there" in joined and "without travel limits" in joined
    assert "travel ±2 cm (reference clipped)" in joined
