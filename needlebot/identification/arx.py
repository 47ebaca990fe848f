"""ARX models of the motor axes and their state-space forms (paper §3.1, eqs. 20 and 28–32).

Convention (SISO, one axis), u = commanded motor angle (rad), y = block position (m), both at
the sample time Ts; u(k) is the command applied over [t_k, t_k + Ts), y(k) the encoder at t_k:

    y(k) + a_1 y(k-1) + ... + a_na y(k-na) = b_0 u(k-nk) + ... + b_(nb-1) u(k-nk-nb+1) + e(k)

The paper's form is na = n, nb = 1, nk = 0.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import block_diag

from needlebot.core.errors import UserError
from needlebot.kinematics import AXIS_NAMES


@dataclass(frozen=True, eq=False)
class StateSpace:
    """Discrete LTI model x(k+1) = A x(k) + B u(k), y(k) = C x(k) + D u(k), sample time ts_s (s).

    Shapes: A (n, n), B (n, m), C (p, n), D (p, m).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    ts_s: float

    def __post_init__(self) -> None:
        n, m = self.B.shape
        if self.A.shape != (n, n) or self.C.shape[1] != n or self.D.shape != (self.C.shape[0], m):
            raise UserError(
                f"inconsistent state-space shapes A{self.A.shape} B{self.B.shape} "
                f"C{self.C.shape} D{self.D.shape}"
            )

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    def simulate(self, u: ArrayLike, x0: ArrayLike | None = None) -> np.ndarray:
        """Outputs (N, p) for inputs ``u`` (N, m) from state ``x0`` (n,) (zeros by default)."""
        u = np.asarray(u, dtype=float)
        if u.ndim == 1:
            u = u[:, None]
        if u.shape[1] != self.B.shape[1]:
            raise UserError(f"u must have shape (N, {self.B.shape[1]}), got {u.shape}")
        x = np.zeros(self.n_states) if x0 is None else np.asarray(x0, dtype=float).copy()
        y = np.empty((len(u), self.C.shape[0]))
        for k, uk in enumerate(u):
            y[k] = self.C @ x + self.D @ uk
            x = self.A @ x + self.B @ uk
        return y


@dataclass(frozen=True, eq=False)
class ARXModel:
    """One axis's ARX model (see the module docstring for the convention).

    Attributes:
        a: (na,) output coefficients a_1..a_na.
        b: (nb,) input coefficients b_0..b_(nb-1) (m/rad).
        nk: input delay in samples.
        ts_s: sample time (s).
        history: (N, na + nb) parameter estimates per sample (Kalman filter), or None.
        noise_std: std of the equation error e(k) on the estimation data (m), or None.
    """

    a: np.ndarray
    b: np.ndarray
    nk: int = 0
    ts_s: float = 0.01
    history: np.ndarray | None = field(default=None, repr=False)
    noise_std: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", np.atleast_1d(np.asarray(self.a, dtype=float)))
        object.__setattr__(self, "b", np.atleast_1d(np.asarray(self.b, dtype=float)))
        if self.a.ndim != 1 or self.b.ndim != 1 or len(self.b) < 1:
            raise UserError("ARX coefficients a and b must be 1-D, with at least one b")
        if self.nk < 0:
            raise UserError(f"input delay nk must be >= 0, got {self.nk}")
        if not (np.all(np.isfinite(self.a)) and np.all(np.isfinite(self.b))):
            raise UserError("ARX coefficients must be finite")

    @property
    def na(self) -> int:
        return len(self.a)

    @property
    def nb(self) -> int:
        return len(self.b)

    @property
    def theta(self) -> np.ndarray:
        """(na + nb,) parameter vector [a_1..a_na, b_0..b_(nb-1)]."""
        return np.concatenate([self.a, self.b])

    @property
    def static_gain(self) -> float:
        """DC gain sum(b) / (1 + sum(a)) (m/rad)."""
        return float(self.b.sum() / (1.0 + self.a.sum()))

    # ------------------------------------------------------------------ prediction
    def predict(self, u: ArrayLike, y: ArrayLike) -> np.ndarray:
        """One-step-ahead predictions (N,) from measured ``u`` and ``y`` (N,); the first
        ``max(na, nk + nb - 1)`` samples use zeros for the unknown past."""
        u, y = np.asarray(u, dtype=float), np.asarray(y, dtype=float)
        yhat = np.zeros(len(y))
        for k in range(len(y)):
            yhat[k] = self._equation(k, u, y)
        return yhat

    def simulate(self, u: ArrayLike, y_init: ArrayLike | None = None) -> np.ndarray:
        """Free-run simulation (N,) driven by ``u`` (N,); ``y_init`` seeds the first samples
        (their count is taken as known outputs), zeros otherwise."""
        u = np.asarray(u, dtype=float)
        y = np.zeros(len(u))
        n0 = 0
        if y_init is not None:
            y_init = np.asarray(y_init, dtype=float)
            n0 = len(y_init)
            y[:n0] = y_init
        for k in range(n0, len(u)):
            y[k] = self._equation(k, u, y)
        return y

    def _equation(self, k: int, u: np.ndarray, y: np.ndarray) -> float:
        total = 0.0
        for i, ai in enumerate(self.a, start=1):
            if k - i >= 0:
                total -= ai * y[k - i]
        for j, bj in enumerate(self.b):
            idx = k - self.nk - j
            if idx >= 0:
                total += bj * u[idx]
        return total

    # ------------------------------------------------------------------ state space
    def state_space(self) -> StateSpace:
        """The realisation of :func:`realisation`, with state
        ``x(k) = [y(k), ..., y(k-na+1), u(k-1), ..., u(k-M)]`` and ``y(k) = C x(k)`` (D = 0).

        A model with ``nk = 0`` is read with an input delay of one sample (the encoder at t_k
        is the output one sample after the command took effect), as the MPC reads it.
        """
        a = self.a if self.na else np.zeros(1)
        A, B, C = realisation(a, self.b, max(self.nk, 1))
        return StateSpace(A, B, C, np.zeros((1, 1)), self.ts_s)

    def companion(self) -> StateSpace:
        """The paper's companion form (eqs. 28–30) for nb = 1: A companion of a, B = [0..0 b_0]^T,
        C = [0..0 1]. In the paper's reading C x(k+1) = y(k) (the state holds past outputs)."""
        if self.nb != 1:
            raise UserError("the paper's companion form (eqs. 28-30) has one input term, nb = 1")
        n = self.na
        A = np.zeros((n, n))
        A[:-1, 1:] = np.eye(n - 1)
        A[-1] = -self.a[::-1]
        B = np.zeros((n, 1))
        B[-1, 0] = self.b[0]
        C = np.zeros((1, n))
        C[0, -1] = 1.0
        return StateSpace(A, B, C, np.zeros((1, 1)), self.ts_s)

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict:
        return {
            "a": self.a.tolist(),
            "b": self.b.tolist(),
            "nk": int(self.nk),
            "ts_s": float(self.ts_s),
            "noise_std": None if self.noise_std is None else float(self.noise_std),
            "static_gain": self.static_gain,
        }

    @classmethod
    def from_dict(cls, data: dict) -> ARXModel:
        return cls(
            a=np.asarray(data["a"], dtype=float),
            b=np.asarray(data["b"], dtype=float),
            nk=int(data.get("nk", 0)),
            ts_s=float(data["ts_s"]),
            noise_std=data.get("noise_std"),
        )


@dataclass(frozen=True, eq=False)
class PlantModel:
    """The identified 4-axis model: one :class:`ARXModel` per axis (x_a, y_a, x_b, y_b),
    block-diagonal as a MIMO model (paper eqs. 31–32, 38–40). Units: u in rad, y in m."""

    axes: tuple[ARXModel, ...]
    ts_s: float = 0.01
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.axes) != 4:
            raise UserError(f"a PlantModel has 4 axes {AXIS_NAMES}, got {len(self.axes)}")
        for name, axis in zip(AXIS_NAMES, self.axes, strict=True):
            if abs(axis.ts_s - self.ts_s) > 1e-12:
                raise UserError(f"axis {name} has Ts = {axis.ts_s} s, the model {self.ts_s} s")

    def state_space(self) -> StateSpace:
        """Block-diagonal MIMO realisation of the axes' :meth:`ARXModel.state_space`."""
        return _block_diagonal([ax.state_space() for ax in self.axes], self.ts_s)

    def companion(self) -> StateSpace:
        """Block-diagonal MIMO form of the paper's companion models (eqs. 31–32)."""
        return _block_diagonal([ax.companion() for ax in self.axes], self.ts_s)

    def to_dict(self) -> dict:
        return {
            "ts_s": float(self.ts_s),
            "units": {"u": "rad (motor angle command)", "y": "m (block position)", "t": "s"},
            "convention": "y(k) + sum a_i y(k-i) = sum_j b_j u(k-nk-j) + e(k)",
            "axes": {name: ax.to_dict() for name, ax in zip(AXIS_NAMES, self.axes, strict=True)},
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, data: dict) -> PlantModel:
        try:
            axes = tuple(ARXModel.from_dict(data["axes"][name]) for name in AXIS_NAMES)
            return cls(axes=axes, ts_s=float(data["ts_s"]), meta=dict(data.get("meta", {})))
        except KeyError as exc:
            raise UserError(f"model data lacks {exc}") from None

    def to_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def from_json(cls, path: str | Path) -> PlantModel:
        return cls.from_dict(json.loads(Path(path).read_text()))


def realisation(a: ArrayLike, b: ArrayLike, nk: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State space (A (n, n), B (n, 1), C (1, n)) of ``y(k) + Σ a_i y(k-i) = Σ b_j u(k-nk-j)``,
    nk >= 1, with the measurable state ``s(k) = [y(k..k-na+1), u(k-1..k-M)]``,
    ``M = max(nk + nb - 2, 1)``: ``s(k+1) = A s(k) + B u(k)``, ``y(k) = C s(k)``."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if nk < 1:
        raise UserError(f"realisation needs an input delay nk >= 1, got {nk}")
    na, nb = len(a), len(b)
    m = max(nk + nb - 2, 1)
    n = na + m
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    A[0, :na] = -a
    for j, bj in enumerate(b):
        lag = nk + j - 1  # y(k+1) needs u(k - lag)
        if lag == 0:
            B[0, 0] += bj
        else:
            A[0, na + lag - 1] += bj
    A[1:na, : na - 1] = np.eye(na - 1)
    B[na, 0] = 1.0
    A[na + 1 :, na : n - 1] = np.eye(m - 1)
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return A, B, C


def _block_diagonal(parts: list[StateSpace], ts_s: float) -> StateSpace:
    """The parallel (block-diagonal) connection of SISO models."""
    return StateSpace(
        block_diag(*[p.A for p in parts]),
        block_diag(*[p.B for p in parts]),
        block_diag(*[p.C for p in parts]),
        block_diag(*[p.D for p in parts]),
        ts_s,
    )
