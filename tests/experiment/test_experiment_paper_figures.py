"""The paper figures' styles: which case is the headline, and that it stands out (thicker, on
top) while supplementary cases are dotted."""

from pathlib import Path

from needlebot.experiment.figures import headline_label, line_styles
from needlebot.experiment.spec import load_experiment

PAPER = Path(__file__).resolve().parents[2] / "experiments" / "paper_table1.toml"


def test_headline_is_the_first_main_controller_that_is_no_paper_row():
    cfg = load_experiment(PAPER)
    assert headline_label(cfg) == "mpc-delay-aware"  # mpc-paper reproduces the paper's MPC


def test_headline_drawn_thickest_and_on_top():
    cfg = load_experiment(PAPER)
    labels = [c.label for c in cfg.controllers]
    styles = line_styles(cfg, labels)
    head = styles["mpc-delay-aware"]
    others = [v for k, v in styles.items() if k != "mpc-delay-aware"]
    assert all(head["lw"] > o["lw"] and head["zorder"] > o["zorder"] for o in others)
    assert styles["mpc-delay-aware-cold"]["ls"] == ":"  # supplementary
    dashes = {(v["color"], str(v["ls"])) for v in styles.values()}
    assert len(dashes) == len(labels)  # no two cases drawn alike
