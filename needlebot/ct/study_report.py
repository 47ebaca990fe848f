"""The CT study's table (Markdown) and figure (PNG, beside the clinical figures)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: Columns of the summary table: (row key, heading).
COLUMNS = (
    ("error_true_mm", "true tip error"),
    ("registration_mm", "registration"),
    ("control_mm", "control"),
    ("imaging_mm", "imaging"),
    ("error_image_mm", "error in the image"),
    ("image_minus_true_mm", "|image - true|"),
)


#: Published targeting errors of CT-guided robots (mm): (label, low, high) ranges or values.
CLINICAL_MM: tuple[tuple[str, float, float], ...] = (
    ("iSYS-1 phantom", 1.61, 2.04),
    ("AcuBot", 1.2, 1.2),
    ("EPIONE swine (mean +- sd)", 1.5, 4.1),
    ("Maxio biopsy (median)", 1.0, 1.0),
)


def table(summary: list[dict], wall_s: float, n_rows: int) -> str:
    head = (
        "| slice (mm) | link | n | "
        + " | ".join(h for _, h in COLUMNS)
        + " | TRE actual mean / p95 | TRE predicted mean |"
    )
    rule = "|" + "---|" * (len(COLUMNS) + 5)
    lines = [
        "# CT targeting error budget",
        "",
        "Median / p95 over placements (mm). Parts: registration = the planned tip's true image "
        "minus the aim; control = the physics tip minus the planned tip; imaging = the tip found "
        "in the confirmation scan minus the true tip. TRE at the workspace centre (0, 0, -45) mm.",
        "",
        head,
        rule,
    ]
    for e in summary:
        cells = " | ".join(
            f"{e[k]['median']:.3f} / {e[k]['p95']:.3f}" if k in e else "-" for k, _ in COLUMNS
        )
        lines.append(
            f"| {e['slice_mm']:g} | {e['link']} | {e['n']} | {cells} | "
            f"{e['tre_actual_mean_mm']:.3f} / {e['tre_actual_p95_mm']:.3f} | "
            f"{e['tre_predicted_mean_mm']:.3f} |"
        )
    lines += ["", f"{n_rows} rows in {wall_s:.1f} s wall.", ""]
    return "\n".join(lines)


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from needlebot.core.atomic import atomic_path

    rows = [r for r in rows if "error_true_mm" in r]
    if not rows:
        return
    groups = sorted({(r["slice_mm"], r["link"]) for r in rows}, key=lambda g: (g[0], g[1]))
    fig, ax = plt.subplots(figsize=(7.5, 3.6), dpi=110)
    data = [[r["error_true_mm"] for r in rows if (r["slice_mm"], r["link"]) == g] for g in groups]
    image = [[r["error_image_mm"] for r in rows if (r["slice_mm"], r["link"]) == g] for g in groups]
    pos = np.arange(len(groups))
    ax.boxplot(
        data,
        positions=pos - 0.17,
        widths=0.3,
        patch_artist=True,
        boxprops={"facecolor": "#9ecae1"},
        medianprops={"color": "k"},
        showfliers=False,
    )
    ax.boxplot(
        image,
        positions=pos + 0.17,
        widths=0.3,
        patch_artist=True,
        boxprops={"facecolor": "#fdae6b"},
        medianprops={"color": "k"},
        showfliers=False,
    )
    x0 = len(groups)
    for i, (_, lo, hi) in enumerate(CLINICAL_MM):
        x = x0 + i
        ax.plot([x, x], [lo, hi], color="#636363", lw=6 if hi > lo else 0, solid_capstyle="butt")
        ax.plot([x], [(lo + hi) / 2], "o", color="#636363")
    ax.set_xticks(list(pos) + [x0 + i for i in range(len(CLINICAL_MM))])
    ax.set_xticklabels(
        [f"{s:g} mm\n{name}" for s, name in groups]
        + [c[0].replace(" ", "\n", 1) for c in CLINICAL_MM],
        fontsize=7,
    )
    ax.set_ylabel("3-D tip error at the target (mm)")
    ax.set_title(
        "needlebot CT targeting (blue: true, orange: in the confirmation scan) vs published robots",
        fontsize=8,
    )
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
