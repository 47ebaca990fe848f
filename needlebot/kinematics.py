"""Kinematics of the two-block needle robot (SPEC §1), in SI units.

Joint coordinates ``q = (x_a, y_a, x_b, y_b)`` (m): the horizontal positions of the pivots of
block a (upper, at height ``d``) and block b (lower, the world origin at home). The needle is a
straight rod through both pivots; its tip sits ``h`` below block b's pivot, on the side opposite
block a:

    tip = p_b + h * (p_b - p_a) / |p_b - p_a|,   p_a = (x_a, y_a, d),  p_b = (x_b, y_b, 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from needlebot.core.checks import bounds, check_fields
from needlebot.core.errors import UserError

#: Angular samples used when the preferred inverse solution is out of travel (see ``inverse``).
_CIRCLE_SAMPLES = 1440
#: Bisection steps to refine the admissible end of an arc (2 pi / 1440 / 2**40 rad: exact enough).
_BISECT_STEPS = 40
#: Relative slack on |z_t| <= h, so that a tip computed by ``forward`` always inverts.
_LENGTH_SLACK = 1e-9


#: The joint coordinates, in the order every array of 4 uses.
AXIS_NAMES: tuple[str, str, str, str] = ("x_a", "y_a", "x_b", "y_b")


class UnreachableError(UserError):
    """A target that no admissible joint position reaches; the message names the limit."""


@dataclass(frozen=True)
class Geometry:
    """The robot's fixed dimensions (m), each > 0 and <= 1 m.

    Attributes:
        d: vertical distance from block b's pivot up to block a's pivot (m).
        h: needle length below block b's pivot, pivot to tip (m).
        travel_a: travel of block a along x and along y, +- from centre (m).
        travel_b: travel of block b along x and along y, +- from centre (m).
    """

    d: float = field(default=0.03, metadata=bounds(0.0, 1.0, "m", low_open=True))
    h: float = field(default=0.05, metadata=bounds(0.0, 1.0, "m", low_open=True))
    travel_a: float = field(default=0.02, metadata=bounds(0.0, 1.0, "m", low_open=True))
    travel_b: float = field(default=0.02, metadata=bounds(0.0, 1.0, "m", low_open=True))

    def __post_init__(self) -> None:
        check_fields(self, "geometry")

    # ------------------------------------------------------------------ limits
    @property
    def q_max(self) -> np.ndarray:
        """(4,) upper travel limits of (x_a, y_a, x_b, y_b) (m); the lower ones are ``-q_max``."""
        return np.array([self.travel_a, self.travel_a, self.travel_b, self.travel_b])

    def travel_violation(self, q: ArrayLike, tol: float = 1e-12) -> str | None:
        """Describe the first travel limit that ``q`` (4,) exceeds, or None when within travel."""
        q = np.asarray(q, dtype=float)
        for i, name in enumerate(AXIS_NAMES):
            limit = self.q_max[i]
            if abs(q[i]) > limit + tol:
                block = "a" if i < 2 else "b"
                return (
                    f"block {block} travel exceeded: {name} = {q[i] * 1e3:+.3f} mm is beyond "
                    f"+-{limit * 1e3:.3f} mm"
                )
        return None

    # ------------------------------------------------------------------ forward
    def forward(self, q: ArrayLike) -> np.ndarray:
        """Needle tip (m) for joint coordinates ``q``: (4,) -> (3,), or (N, 4) -> (N, 3)."""
        q = np.asarray(q, dtype=float)
        single = q.ndim == 1
        q2 = np.atleast_2d(q)
        if q2.shape[-1] != 4 or q2.ndim != 2:
            raise ValueError(f"q must have shape (4,) or (N, 4), got {q.shape}")
        v = self._needle_vector(q2)
        p_b = np.column_stack([q2[:, 2], q2[:, 3], np.zeros(len(q2))])
        tip = p_b + self.h * v / np.linalg.norm(v, axis=1, keepdims=True)
        return tip[0] if single else tip

    def _needle_vector(self, q2: np.ndarray) -> np.ndarray:
        """p_b - p_a for (N, 4) joint coordinates: (N, 3), pointing down along the needle."""
        return np.column_stack(
            [q2[:, 2] - q2[:, 0], q2[:, 3] - q2[:, 1], np.full(len(q2), -self.d)]
        )

    def direction(self, q: ArrayLike) -> np.ndarray:
        """(3,) unit vector along the needle from block a towards the tip."""
        v = self._needle_vector(np.atleast_2d(np.asarray(q, dtype=float)))[0]
        return v / np.linalg.norm(v)

    def tilt(self, q: ArrayLike) -> float:
        """Needle tilt from the vertical, theta = atan(r / d) (rad)."""
        q = np.asarray(q, dtype=float)
        return float(np.arctan2(np.hypot(q[2] - q[0], q[3] - q[1]), self.d))

    # ------------------------------------------------------------------ Jacobian
    def jacobian(self, q: ArrayLike) -> np.ndarray:
        """Analytic d tip / d q at ``q`` (4,): a (3, 4) matrix (m/m)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (4,):
            raise ValueError(f"q must have shape (4,), got {q.shape}")
        v = self._needle_vector(q[None, :])[0]
        n = np.linalg.norm(v)
        u = v / n
        # d(v/|v|)/dv = (I - u u^T) / |v|; v depends on q with dv/dx_a = -e_x, dv/dx_b = +e_x, ...
        m = (np.eye(3) - np.outer(u, u)) * (self.h / n)
        jac = np.empty((3, 4))
        jac[:, 0] = -m[:, 0]
        jac[:, 1] = -m[:, 1]
        jac[:, 2] = m[:, 0]
        jac[:, 3] = m[:, 1]
        jac[0, 2] += 1.0
        jac[1, 3] += 1.0
        return jac

    # ------------------------------------------------------------------ inverse, tip target
    def inverse(self, tip: ArrayLike) -> np.ndarray:
        """Joint coordinates (4,) (m) that put the needle tip at ``tip`` (3,) (m).

        One DOF is redundant. The default resolution (the paper's preference: block a moves
        first, block b only as needed, the two in opposite senses) takes the admissible block-b
        position nearest the origin; where that puts a block out of travel, the rest of the circle
        of candidate block-b positions is searched, so a reachable tip is never refused.

        Raises:
            UnreachableError: the tip is above the pivot (z >= 0), farther than the needle length
                below it, out of the blocks' travel, or not finite; the message names which.
        """
        t = self._check_point(tip, "tip")
        x_t, y_t, z_t = t
        if z_t >= 0.0:
            raise UnreachableError(
                f"tip z = {z_t * 1e3:+.3f} mm is not below block b's pivot: the tip must have z < 0"
            )
        if -z_t > self.h * (1.0 + _LENGTH_SLACK):
            raise UnreachableError(
                f"tip z = {z_t * 1e3:+.3f} mm is farther below block b than the needle length "
                f"h = {self.h * 1e3:.3f} mm"
            )
        z_t = max(z_t, -self.h)
        rho = float(np.sqrt(max(self.h**2 - z_t**2, 0.0)))
        t_xy = np.array([x_t, y_t])
        if rho == 0.0:  # vertical needle (home included): p_a = p_b = tip_xy
            q = np.array([x_t, y_t, x_t, y_t])
            violation = self.travel_violation(q)
            if violation:
                raise UnreachableError(f"tip {self._mm(t)} unreachable: {violation}")
            return q

        # Candidate p_b = t_xy - rho * (cos phi, sin phi); phi is the needle's horizontal heading.
        r_t = float(np.hypot(x_t, y_t))
        phi0 = float(np.arctan2(y_t, x_t)) if r_t > 0 else 0.0
        q0 = self._q_on_circle(t_xy, rho, z_t, phi0)
        if self.travel_violation(q0) is None:
            return q0
        phi = self._nearest_admissible_heading(t_xy, rho, z_t, phi0)
        if phi is None:
            raise UnreachableError(
                f"tip {self._mm(t)} unreachable: every needle heading needs more travel "
                f"(with block b nearest the origin: {self.travel_violation(q0)})"
            )
        return self._q_on_circle(t_xy, rho, z_t, phi)

    def _q_on_circle(self, t_xy: np.ndarray, rho: float, z_t: float, phi: float) -> np.ndarray:
        """Joint coordinates for heading ``phi`` (rad) on the circle of block-b positions."""
        offset = rho * np.array([np.cos(phi), np.sin(phi)])  # (tip - p_b)_xy
        p_b = t_xy - offset
        p_a = p_b - (self.d / abs(z_t)) * offset
        return np.array([p_a[0], p_a[1], p_b[0], p_b[1]])

    def _nearest_admissible_heading(
        self, t_xy: np.ndarray, rho: float, z_t: float, phi0: float
    ) -> float | None:
        """The admissible heading closest in angle to ``phi0`` (|p_b| grows with that angle)."""
        deltas = np.linspace(-np.pi, np.pi, _CIRCLE_SAMPLES, endpoint=False)
        ok = np.array(
            [
                self.travel_violation(self._q_on_circle(t_xy, rho, z_t, phi0 + dp)) is None
                for dp in deltas
            ]
        )
        if not ok.any():
            return self._edge_heading(t_xy, rho, z_t, phi0)
        candidates = np.flatnonzero(ok)
        best = candidates[np.argmin(np.abs(deltas[candidates]))]
        good = float(deltas[best])
        # Refine towards phi0: bisect between the admissible sample and its inadmissible neighbour.
        step = 2 * np.pi / _CIRCLE_SAMPLES
        bad = good - np.sign(good) * step if good != 0 else good
        if good != 0:
            for _ in range(_BISECT_STEPS):
                mid = 0.5 * (good + bad)
                if self.travel_violation(self._q_on_circle(t_xy, rho, z_t, phi0 + mid)) is None:
                    good = mid
                else:
                    bad = mid
        return phi0 + good

    def _edge_heading(
        self, t_xy: np.ndarray, rho: float, z_t: float, phi0: float
    ) -> float | None:
        """The admissible heading closest to ``phi0`` where the admissible headings are too few
        for the samples to find (near a corner of the travel): exactly, from the box the travel
        puts on (cos phi, sin phi), whose arcs on the unit circle end on the box's edges."""
        k_b, k_a = rho, rho * (1.0 + self.d / abs(z_t))  # p = t_xy - k (cos phi, sin phi)
        box = []
        for i in range(2):
            lo_hi = [
                ((t_xy[i] - self.q_max[j]) / k, (t_xy[i] + self.q_max[j]) / k)
                for j, k in ((i + 2, k_b), (i, k_a))
            ]
            box.append((max(v[0] for v in lo_hi), min(v[1] for v in lo_hi)))
        angles = []
        for i, (lo, hi) in enumerate(box):
            for edge in (lo, hi):
                if abs(edge) <= 1.0:
                    other = np.sqrt(1.0 - edge * edge)
                    for o in (other, -other):
                        c, s_ = (edge, o) if i == 0 else (o, edge)
                        angles.append(float(np.arctan2(s_, c)))
        best = None
        for phi in angles:
            if self.travel_violation(self._q_on_circle(t_xy, rho, z_t, phi), tol=1e-10) is None:
                delta = abs((phi - phi0 + np.pi) % (2 * np.pi) - np.pi)
                if best is None or delta < best[0]:
                    best = (delta, phi)
        return None if best is None else best[1]

    # ------------------------------------------------------------------ inverse, needle path
    def inverse_line(self, entry: ArrayLike, target: ArrayLike) -> np.ndarray:
        """Joint coordinates (4,) (m) that align the needle with the line entry -> target.

        A line has four DOF, so q is unique: block a's pivot is where the line crosses z = d,
        block b's where it crosses z = 0.

        Raises:
            UnreachableError: the line is horizontal, the points coincide or are not finite, or
                a crossing point is out of travel.
        """
        e = self._check_point(entry, "entry")
        g = self._check_point(target, "target")
        dz = g[2] - e[2]
        if abs(dz) < 1e-12:
            raise UnreachableError(
                "needle path is horizontal (entry and target at the same z): it never crosses the "
                "block planes z = 0 and z = d"
            )
        direction = (g - e) / dz  # per metre of z
        p_a = e + (self.d - e[2]) * direction
        p_b = e + (0.0 - e[2]) * direction
        q = np.array([p_a[0], p_a[1], p_b[0], p_b[1]])
        violation = self.travel_violation(q)
        if violation:
            raise UnreachableError(
                f"needle path {self._mm(e)} -> {self._mm(g)} unreachable: {violation}"
            )
        return q

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _check_point(p: ArrayLike, what: str) -> np.ndarray:
        arr = np.asarray(p, dtype=float)
        if arr.shape != (3,):
            raise UnreachableError(
                f"{what} must have 3 coordinates (x, y, z) in m, got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise UnreachableError(f"{what} {arr.tolist()} is not finite (NaN or inf)")
        return arr

    @staticmethod
    def _mm(p: np.ndarray) -> str:
        return "(" + ", ".join(f"{v * 1e3:.3f}" for v in p) + ") mm"
