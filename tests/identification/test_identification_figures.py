"""Figures of an identification run: every coefficient curve distinguishable, legends outside
the axes, µm units, written atomically."""

from __future__ import annotations

import matplotlib.pyplot as plt
import pytest

from needlebot.identification import figures, pipeline


@pytest.fixture(scope="module")
def result() -> pipeline.IdentificationResult:
    from needlebot.plant import Plant

    params = pipeline.IdentificationParams(duration_s=6.0, seed=1, sine_check_duration_s=2.0)
    return pipeline.identify_plant(lambda: Plant(seed=1), params)


def _captured(monkeypatch: pytest.MonkeyPatch) -> list[plt.Figure]:
    figs: list[plt.Figure] = []
    save = figures._save

    def keep(fig: plt.Figure, path):  # noqa: ANN001, ANN202
        figs.append(fig)
        return save(fig, path)

    monkeypatch.setattr(figures, "_save", keep)
    return figs


def test_convergence_curves_are_distinguishable(result, tmp_path, monkeypatch) -> None:
    figs = _captured(monkeypatch)
    out = figures.plot_convergence(result, tmp_path / "fig6.png")
    assert out.read_bytes()[:4] == b"\x89PNG" and [p.name for p in tmp_path.iterdir()] == [
        "fig6.png"
    ]
    for ax in figs[0].axes:
        curves = [line for line in ax.get_lines() if len(line.get_xdata()) > 2]
        styles = {(c.get_linestyle(), c.get_linewidth(), c.get_marker()) for c in curves}
        assert len(curves) >= 2 and len(styles) == len(curves)
        legend = ax.get_legend()
        assert legend is not None and legend.get_bbox_to_anchor().x0 >= ax.get_window_extent().x1


def test_validation_errors_are_in_micrometres(result, tmp_path, monkeypatch) -> None:
    figs = _captured(monkeypatch)
    figures.plot_validation(result, tmp_path / "fig7.png")
    labels = [ax.get_ylabel() for ax in figs[0].axes]
    assert "error (µm)" in labels and not any("um" in label for label in labels)
