"""Refresh the measured parts of README.md from the outputs of the main job.

    .venv/bin/needlebot experiment experiments/paper_table1.toml
    .venv/bin/needlebot experiment experiments/step_reach.toml        # optional
    .venv/bin/python scripts/update_readme.py [results/paper_table1] [renders/paper_table1.png]

Replaces the block between ``<!-- table1:start -->`` and ``<!-- table1:end -->`` with the table
the experiment wrote (table1.md) and its wall times (timing.json); pastes the summary of
results/step_reach/step_reach.md between ``<!-- steps:start -->`` and ``<!-- steps:end -->``
when that experiment has run; copies the overlay figure and a video frame into docs/img/
(downscaled) for the README.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from needlebot import atomic

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str]) -> int:
    results = Path(argv[1]) if len(argv) > 1 else ROOT / "results" / "paper_table1"
    frame = Path(argv[2]) if len(argv) > 2 else ROOT / "renders" / "paper_table1.png"
    table = (results / "table1.md").read_text().splitlines()
    rows = [line for line in table if line.startswith("|")]
    timing = json.loads((results / "timing.json").read_text())["wall_time_s"]
    block = "\n".join(
        [
            *rows,
            "",
            f"Measured by the run that wrote `results/{results.name}/`: "
            f"wall time {timing['total_s']:.1f} s in all (identification "
            f"{timing['identification_s']:.1f} s, tuning {timing['tuning_s']:.1f} s, "
            f"runs {timing['runs_s']:.1f} s, report {timing['report_s']:.1f} s, video "
            f"{timing['video_s']:.1f} s).",
        ]
    )
    readme = ROOT / "README.md"
    text = readme.read_text()
    new, n = re.subn(
        r"(<!-- table1:start -->\n).*?(\n<!-- table1:end -->)",
        lambda m: m.group(1) + block + m.group(2),
        text,
        flags=re.S,
    )
    if n != 1:
        print(
            "README.md has no <!-- table1:start --> ... <!-- table1:end --> block", file=sys.stderr
        )
        return 1
    steps = results.parent / "step_reach" / "step_reach.md"
    if steps.exists():
        text = steps.read_text()
        summary = text.split("## Summary over the targets", 1)[1].split("## Every case", 1)[0]
        rows = [line for line in summary.splitlines() if line.startswith("|")]
        new, n = re.subn(
            r"(<!-- steps:start -->\n).*?(\n<!-- steps:end -->)",
            lambda m: m.group(1) + "\n".join(rows) + m.group(2),
            new,
            flags=re.S,
        )
        if n == 1:
            print(f"pasted the summary of {steps}")
    atomic.write_text(readme, new)
    img = ROOT / "docs" / "img"
    img.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    for src, dst, width in (
        (results / "overlay_authors.png", img / "overlay_authors.png", 800),
        (frame, img / "paper_table1_frame.png", 800),
    ):
        if src.exists():
            im = Image.open(src).convert("RGB")
            im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
            with atomic.atomic_path(dst) as tmp:
                im.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(tmp, optimize=True)
            print(f"wrote {dst}")
    print("updated README.md")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
