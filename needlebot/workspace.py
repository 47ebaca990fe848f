"""The reachable workspace of the needle tip: a cloud of tips over admissible joint positions
and its convex hull (trimesh)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from needlebot.kinematics import Geometry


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
    if n_samples < 16:
        raise ValueError(f"n_samples must be at least 16 for a 3-D hull, got {n_samples}")
    rng = np.random.default_rng(seed)
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * 4, indexing="ij")).reshape(4, -1).T
    unit = np.vstack([corners, rng.uniform(-1.0, 1.0, size=(n_samples - len(corners), 4))])
    q = unit * geometry.q_max
    tips = geometry.forward(q)
    hull = trimesh.convex.convex_hull(tips)
    return Workspace(q=q, tips=tips, hull=hull)


def plot_workspace(ws: Workspace, path: str | Path, max_points: int = 6000) -> Path:
    """Write a PNG of the tip cloud (mm) with three views. Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pts = ws.tips[:: max(1, len(ws.tips) // max_points)] * 1e3
    fig = plt.figure(figsize=(12, 4.2))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    ax3.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=0.5, c=pts[:, 2], cmap="viridis")
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    ax3.set_title("tip cloud")
    for i, (a, b, name) in enumerate([(0, 1, "top view (x-y)"), (0, 2, "side view (x-z)")]):
        ax = fig.add_subplot(1, 3, i + 2)
        ax.scatter(pts[:, a], pts[:, b], s=0.5, c=pts[:, 2], cmap="viridis")
        ax.set_xlabel("xyz"[a] + " (mm)")
        ax.set_ylabel("xyz"[b] + " (mm)")
        ax.set_aspect("equal")
        ax.set_title(name)
    fig.suptitle(f"needle-tip workspace: convex hull {ws.volume_m3 * 1e6:.2f} cm^3")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
