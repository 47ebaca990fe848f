"""Text cards and captions fit the frame: for the longest labels, at every resolution, every
line's ink lies inside the frame (checked on the laid-out boxes and on the pixels), tables stay
aligned, and the experiment video's title and end cards say what they must."""

from pathlib import Path

import numpy as np
import pytest

from needlebot import render
from needlebot.render.cards import CardText, layout_card
from needlebot.render.frames import font

SIZES = [(160, 120), (320, 240), (640, 480), (1284, 480), (1920, 1080)]
LONG = "mpc-delay-aware-cold, TD = 250 ± 50 ms, 1 % loss"
TEXTS = [
    CardText(f"{LONG} vs {LONG}", "title"),
    CardText("x" * 300),  # one word longer than any line: broken between characters
    *(CardText(f"Panel {i}: {LONG}", "heading") for i in range(4)),
    *(CardText(f"{LONG}. " * 6) for _ in range(4)),
    CardText(
        render.table_text(["controller", "0", "250"], [[LONG, "0.0116", "0.6155"]] * 8), "mono"
    ),
]
BACKGROUND = (24, 28, 36)


def _ink_boxes(width, height, texts):
    for line in layout_card(width, height, texts):
        f = font(line.size_px, mono=line.mono)
        left, top, right, bottom = f.getbbox(line.text, anchor="la")
        yield line, (line.x + left, line.y + top, line.x + right, line.y + bottom)


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_every_line_of_the_longest_labels_fits(width, height):
    boxes = list(_ink_boxes(width, height, TEXTS))
    assert boxes
    for line, (x0, y0, x1, y1) in boxes:
        assert 0 <= x0 and x1 <= width and 0 <= y0 and y1 <= height, (line.text, width, height)
    card = render.draw_card(width, height, TEXTS)
    assert card.shape == (height, width, 3)
    edge = np.concatenate([card[0], card[-1], card[:, 0], card[:, -1]])
    assert np.all(edge == BACKGROUND)  # no glyph touches the frame's edge
    assert (np.abs(card.astype(int) - BACKGROUND).sum(axis=2) > 60).sum() > 100  # text drawn


def test_short_texts_keep_their_size_and_a_table_stays_aligned():
    table = render.table_text(["case", "std (cm)"], [["a", "0.1"], ["longer name", "12.5"]])
    rows = table.split("\n")
    assert len({len(r) for r in rows}) == 1 and rows[1].startswith("-")
    lines = layout_card(1280, 720, [CardText("Title", "title"), CardText(table, "mono")])
    mono = [ln for ln in lines if ln.mono]
    assert len(mono) == 4 and len({ln.x for ln in mono}) == 1  # one left edge: aligned
    assert lines[0].size_px > mono[0].size_px


@pytest.mark.parametrize("width", [200, 320, 640])
def test_a_caption_is_shrunk_or_cut_to_the_frame(width):
    frame = np.zeros((240, width, 3), np.uint8)
    out = render.draw_caption(frame, [LONG * 2, "t =  5.00 s"])
    lit = np.nonzero((out > 200).any(axis=2).any(axis=0))[0]
    assert lit.size and lit.max() < width - 1


PAPER = Path(__file__).resolve().parents[2] / "experiments" / "paper_table1.toml"


def test_title_card_names_the_robot_each_controller_and_the_protocol_difference():
    from needlebot.experiment.assemble import case_setup
    from needlebot.experiment.spec import load_experiment
    from needlebot.experiment.video import video_cases
    from needlebot.experiment.videocards import title_texts

    cfg = load_experiment(PAPER)
    setups = [case_setup(cfg, c, None, {}) for c in video_cases(cfg)]
    texts = title_texts(cfg, setups)
    words = " ".join(t.text for t in texts)
    assert "CT-guided biopsy needle positioner with 4 motors" in words
    assert "Left: mpc-paper" in words and "Right: mpc-delay-aware" in words
    assert "The paper's MPC" in words and "predicts through the delay it is told" in words
    assert "Not the same protocol" in words and "0.5 s lead-in at rest" in words
    assert "no lead-in" in words
    for width, height in SIZES:
        for _, (x0, y0, x1, y1) in _ink_boxes(width, height, texts):
            assert 0 <= x0 and x1 <= width and 0 <= y0 and y1 <= height


def test_end_card_has_the_runs_table_1_numbers():
    from needlebot.experiment.result import CaseResult
    from needlebot.experiment.spec import load_experiment
    from needlebot.experiment.videocards import end_texts

    cfg = load_experiment(PAPER)
    results = [
        CaseResult(label, name, d, None, 1001, seed=s, metrics={"ya_error_std_cm": v + s * 1e-4})
        for label, name, v in (("mpc-paper", "mpc-paper", 0.6), ("mpc-delay-aware", "mpc", 0.01))
        for d in (0.0, 250.0)
        for s in cfg.case_seeds
    ]
    texts = end_texts(cfg, results, ["mpc-paper"])
    assert texts is not None
    table = [t.text for t in texts if t.role == "mono"][0]
    rows = {r.split()[1] if r.startswith("*") else r.split()[0]: r for r in table.split("\n")}
    mean = 0.6 + np.mean(cfg.case_seeds) * 1e-4
    assert f"{mean:.4f}" in rows["mpc-paper"] and rows["mpc-paper"].startswith("*")
    assert "0.5 s" in rows["mpc-delay-aware"] and "0.6625" in table  # the paper's MPC at 250
    for width, height in SIZES:
        for _, (x0, y0, x1, y1) in _ink_boxes(width, height, texts):
            assert 0 <= x0 and x1 <= width and 0 <= y0 and y1 <= height
