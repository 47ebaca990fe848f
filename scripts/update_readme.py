"""Refresh the measured parts of README.md from the outputs of the experiments.

    .venv/bin/needlebot experiment experiments/paper_table1.toml
    .venv/bin/needlebot experiment experiments/telesurgery.toml --no-video   # optional
    .venv/bin/needlebot experiment experiments/step_reach.toml               # optional
    .venv/bin/python scripts/update_readme.py [results/paper_table1] [renders/paper_table1.png]
    .venv/bin/python scripts/update_readme.py --images-only ...   # only docs/img/

Replaces the block between ``<!-- table1:start -->`` and ``<!-- table1:end -->`` with the tables
the experiment wrote (table1.md: Table 1 over seeds, by protocol) and its wall times
(timing.json); pastes results/telesurgery/robustness.md and its wall time between
``<!-- robustness:start -->`` and ``<!-- robustness:end -->``, and the summary of
results/step_reach/step_reach.md between ``<!-- steps:start -->`` and ``<!-- steps:end -->``, when
those experiments have run; copies the overlay figure, the robustness figure, a video frame and
the video's title and end cards into docs/img/ (downscaled) for the README. Every number pasted
comes from those files.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from needlebot.core import atomic

ROOT = Path(__file__).resolve().parent.parent
#: The robustness figure's copy for the README.
FIGURE = "docs/img/robustness_ya_std.png"


def replace_block(text: str, name: str, block: str) -> tuple[str, bool]:
    """``text`` with the block between ``<!-- name:start -->`` and ``<!-- name:end -->``
    replaced by ``block``; whether the markers were found."""
    new, n = re.subn(
        rf"(<!-- {name}:start -->\n).*?(\n<!-- {name}:end -->)",
        lambda m: m.group(1) + block + m.group(2),
        text,
        flags=re.S,
    )
    return new, n == 1


def body(markdown: str) -> list[str]:
    """The lines of a report after its title, its sections demoted one level (## -> ###)."""
    lines = markdown.splitlines()[1:]
    while lines and not lines[0].strip():
        lines = lines[1:]
    return [("#" + line) if line.startswith("## ") else line for line in lines]


def wall_line(results: Path) -> str:
    """The run's wall times from its timing.json."""
    t = json.loads((results / "timing.json").read_text())["wall_time_s"]
    return (
        f"Measured by the run that wrote `results/{results.name}/`: "
        f"wall time {t['total_s']:.1f} s in all (identification {t['identification_s']:.1f} s, "
        f"tuning {t['tuning_s']:.1f} s, runs {t['runs_s']:.1f} s, report {t['report_s']:.1f} s, "
        f"video {t['video_s']:.1f} s)."
    )


def main(argv: list[str]) -> int:
    images_only = "--images-only" in argv
    argv = [a for a in argv if a != "--images-only"]
    results = Path(argv[1]) if len(argv) > 1 else ROOT / "results" / "paper_table1"
    frame = Path(argv[2]) if len(argv) > 2 else ROOT / "renders" / "paper_table1.png"
    if images_only:
        copy_images(results, results.parent / "telesurgery", frame)
        return 0
    readme = ROOT / "README.md"
    text = readme.read_text()
    table = body((results / "table1.md").read_text())
    text, ok = replace_block(text, "table1", "\n".join([*table, "", wall_line(results)]))
    if not ok:
        print(
            "README.md has no <!-- table1:start --> ... <!-- table1:end --> block", file=sys.stderr
        )
        return 1
    robust = results.parent / "telesurgery"
    if (robust / "robustness.md").exists():
        block = [*body((robust / "robustness.md").read_text()), "", wall_line(robust)]
        if (robust / "robustness_ya_std.png").exists():
            block += ["", f"![y_a error std over the runs]({FIGURE})"]
        text, ok = replace_block(text, "robustness", "\n".join(block))
        if ok:
            print(f"pasted {robust / 'robustness.md'}")
    steps = results.parent / "step_reach" / "step_reach.md"
    if steps.exists():
        summary = steps.read_text().split("## Summary over the targets", 1)[1]
        rows = [
            line
            for line in summary.split("## Every case", 1)[0].splitlines()
            if line.startswith("|")
        ]
        text, ok = replace_block(text, "steps", "\n".join(rows))
        if ok:
            print(f"pasted the summary of {steps}")
    atomic.write_text(readme, text)
    copy_images(results, robust, frame)
    print("updated README.md")
    return 0


def copy_images(results: Path, robust: Path, frame: Path) -> None:
    """The README's figures, downscaled into docs/img/: the overlay, the robustness figure, a
    video frame and the video's title and end cards (those that exist)."""
    img = ROOT / "docs" / "img"
    img.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    for src, dst, width in (
        (results / "overlay_authors.png", img / "overlay_authors.png", 800),
        (robust / "robustness_ya_std.png", img / "robustness_ya_std.png", 900),
        (frame, img / "paper_table1_frame.png", 800),
        (frame.with_name(frame.stem + "_title.png"), img / "paper_table1_title.png", 800),
        (frame.with_name(frame.stem + "_end.png"), img / "paper_table1_end.png", 800),
    ):
        if src.exists():
            im = Image.open(src).convert("RGB")
            im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
            with atomic.atomic_path(dst) as tmp:
                im.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(tmp, optimize=True)
            print(f"wrote {dst}")


if __name__ == "__main__":
    sys.exit(main(sys.argv))
