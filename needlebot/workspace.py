"""The reachable workspace of the needle tip: a cloud of tips over admissible joint positions
and its convex hull (trimesh)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from needlebot.core.atomic import atomic_path
from needlebot.core.errors import UserError
from needlebot.kinematics import Geometry

#: Fewest samples for a 3-D hull (the 16 corners of the travel box are always included).
MIN_SAMPLES = 16
#: Most samples accepted (about 60 bytes of memory each, plus the hull's work).
MAX_SAMPLES = 2_000_000


@dataclass(frozen=True, eq=False)
class Workspace:
    """Sampled workspace.

    Attributes:
        q: (N, 4) admissible joint positions sampled (m).
        tips: (N, 3) their tip positions (m).
        hull: convex hull of ``tips`` (a watertight trimesh.Trimesh, m).
    """

    q: np.ndarray
    tips: np.ndarray
    hull: trimesh.Trimesh

    @property
    def volume_m3(self) -> float:
        """Volume of the convex hull (m^3)."""
        return float(self.hull.volume)

    @property
    def bounds_m(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds of the tip cloud: [min, max] (m)."""
        return np.vstack([self.tips.min(axis=0), self.tips.max(axis=0)])


def sample_workspace(geometry: Geometry, n_samples: int = 20000, seed: int = 0) -> Workspace:
    """Sample ``n_samples`` joint positions uniformly in the travel box (corners included, so the
    hull reaches the extremes) and return the tip cloud and its convex hull."""
    if not MIN_SAMPLES <= n_samples <= MAX_SAMPLES:
        raise UserError(
            f"n_samples must be within {MIN_SAMPLES}..{MAX_SAMPLES:,} (a 3-D hull needs "
            f"{MIN_SAMPLES}; the upper limit bounds memory), got {n_samples:,}"
        )
    rng = np.random.default_rng(seed)
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * 4, indexing="ij")).reshape(4, -1).T
    unit = np.vstack([corners, rng.uniform(-1.0, 1.0, size=(n_samples - len(corners), 4))])
    q = unit * geometry.q_max
    tips = geometry.forward(q)
    hull = trimesh.convex.convex_hull(tips)
    return Workspace(q=q, tips=tips, hull=hull)


def plot_workspace(ws: Workspace, path: str | Path, max_points: int = 6000) -> Path:
    """Write a PNG (atomically) of the tip cloud (mm) in three views, coloured by the tip's
    height, with a colour bar. ``path`` must end in ``.png``. Returns the path written."""
    from matplotlib.figure import Figure  # no pyplot: the caller's backend stays

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise UserError(
            f"the workspace plot is a PNG file: the path must end in .png, got {str(path)!r}"
        )
    pts = ws.tips[:: max(1, len(ws.tips) // max_points)] * 1e3
    fig = Figure(figsize=(13, 4.2))
    grid = fig.add_gridspec(1, 4, width_ratios=[1.2, 1, 1, 0.05])
    ax3 = fig.add_subplot(grid[0, 0], projection="3d")
    height = pts[:, 2]
    ax3.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=0.5, c=height, cmap="viridis")
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    ax3.set_title("tip cloud")
    for i, (a, b, name) in enumerate([(0, 1, "top view (x-y)"), (0, 2, "side view (x-z)")]):
        ax = fig.add_subplot(grid[0, i + 1])
        points = ax.scatter(pts[:, a], pts[:, b], s=0.5, c=height, cmap="viridis")
        ax.set_xlabel("xyz"[a] + " (mm)")
        ax.set_ylabel("xyz"[b] + " (mm)")
        ax.set_aspect("equal")
        ax.set_title(name)
    fig.colorbar(points, cax=fig.add_subplot(grid[0, 3]), label="tip height z (mm)")
    fig.suptitle(f"needle-tip workspace: convex hull {ws.volume_m3 * 1e6:.2f} cm³")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    return path
