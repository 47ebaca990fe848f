"""The MPC's unconstrained step as one small product per axis.

In the block-tracking MPC everything a step does when no bound is active is affine in
``w = [z, y, 1]`` (``z = [s, u_prev, d, r_g]`` the controller's buffer, ``y`` the measured
blocks): the disturbance update (or the output write), the moves ``dU = K z``, the first command
``u = u_prev + dU[:, 0]``, the state update ``s = A s + B u``, and the planned commands
``u_prev + cumsum(dU)`` over the control horizon. Each axis's rows depend only on that axis's
entries of ``w``, so the map is stored as four dense blocks (one batched product): the bound
rows come scaled so that the unconstrained optimum is feasible exactly when they all lie in
[-1, 1]. Only when one does not is the controller's own constrained step used.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: The unit roundoff of float64 (half its machine epsilon).
_UNIT_ROUNDOFF = 2.0**-53


class FastPath:
    """The per-axis affine step of ``mpc`` (built once, after its gains).

    ``ok = fast.step(y, ref_flat)``: gathers ``w``, forms every row in one batched product and,
    when the bound rows are within [-1, 1], writes ``s``, ``u_prev`` and ``d`` into the
    controller's buffer (True); otherwise writes nothing (False).
    """

    def __init__(self, mpc: Any) -> None:
        """``mpc``: the block-tracking ``MPC`` whose gains and buffer are used."""
        st = mpc.settings
        nc, npred, ns = st.nc_steps, st.np_steps, mpc._ns
        nz = len(mpc._z)
        ncol = nz + 5  # w = [z, y (4), 1]
        y0, one = nz, nz + 4
        u_col = ns + np.arange(4)
        d_col = ns + 4 + np.arange(4)
        chk_du, chk_u, s_new, u_new, d_new = _affine_rows(mpc)
        # per axis: its columns of w and its rows of each part (padded to equal sizes)
        sizes = np.diff(mpc._s_off)
        n_s = int(sizes.max())
        cols, rows, dst = [], [], []
        for i in range(4):
            s_idx = np.arange(mpc._s_off[i], mpc._s_off[i + 1])
            pad = n_s - len(s_idx)
            r_idx = ns + 8 + i * npred + np.arange(npred)
            cols.append(
                np.concatenate(
                    [s_idx, [one] * pad, [u_col[i], d_col[i], y0 + i], r_idx, [one]]
                ).astype(int)
            )
            rows.append((s_idx, pad, i))
            dst.append(np.concatenate([s_idx, [u_col[i], d_col[i]]]))
        n_col = len(cols[0])
        n_row = 2 * nc + n_s + 2
        blocks = np.zeros((4, n_row, n_col))
        for i in range(4):
            s_idx, pad, _ = rows[i]
            part = np.vstack(
                [
                    chk_du[i * nc : (i + 1) * nc],
                    chk_u[i * nc : (i + 1) * nc],
                    s_new[s_idx],
                    np.zeros((pad, ncol)),
                    u_new[i : i + 1],
                    d_new[i : i + 1],
                ]
            )
            # the columns of other axes must be zero: the per-axis product is then exact
            mask = np.zeros(ncol, dtype=bool)
            mask[cols[i]] = True
            if np.any(part[:, ~mask]):
                raise _NotBlockwise
            blocks[i] = part[:, cols[i]]
            if pad:  # padded columns point at the constant 1: their weight must be 0
                blocks[i][:, len(s_idx) : len(s_idx) + pad] = 0.0
        self._blocks = blocks
        self._w_idx = np.concatenate(cols)
        self._cols = np.stack(cols)  # (4, n_col): each axis's columns of w
        if len(mpc._w) != ncol or mpc._w[one] != 1.0:
            raise _NotBlockwise  # not the layout this product was built for
        src = []
        for i in range(4):
            s_idx, pad, _ = rows[i]
            base = i * n_row + 2 * nc
            src.append(
                np.concatenate([base + np.arange(len(s_idx)), [base + n_s, base + n_s + 1]]).astype(
                    int
                )
            )
        self._src = np.concatenate(src)
        self._dst = np.concatenate(dst).astype(int)
        self._ref_idx = mpc._ref_idx
        for shared in (self._blocks, self._w_idx, self._cols, self._src, self._dst):
            shared.flags.writeable = False  # shared with copies (:meth:`copy_for`)
        self._bind(mpc)

    def _bind(self, mpc: Any) -> None:
        """Point at ``mpc``'s buffer and allocate this step's own scratch arrays."""
        nc, nz = mpc.settings.nc_steps, len(mpc._z)
        n_row, n_col = self._blocks.shape[1:]
        self._mpc = mpc
        self._w_ext = mpc._w  # [z, y, 1]: z is the controller's own buffer
        self._w = np.empty((4, n_col, 1))
        self._out = np.empty((4, n_row, 1))
        self._check = self._out[:, : 2 * nc, 0]
        self._check_abs = np.empty(self._check.shape)
        self._check_over = np.empty(self._check.shape, dtype=bool)
        self._z = mpc._z
        self._y_part = self._w_ext[nz : nz + 4]
        self._r_g = mpc._r_g
        self._w_flat = self._w.reshape(-1)
        self._out_flat = self._out.reshape(-1)
        # A bound row that broke the last full step, as (columns, row, |row|), or None.
        self._probe: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        n = self._cols.shape[1]
        gamma = n * _UNIT_ROUNDOFF / (1.0 - n * _UNIT_ROUNDOFF)  # a length-n dot's error bound
        self._probe_tol = 4.0 * gamma  # the product's error and the probe's, with room
        self.probe_exits = 0  # steps the probe alone decided

    def copy_for(self, mpc: Any) -> FastPath:
        """This fast path for ``mpc``, a copy of the core it was built for: the same (read-only)
        blocks and indices, ``mpc``'s buffer and new scratch arrays."""
        twin = object.__new__(FastPath)
        twin._blocks, twin._w_idx, twin._cols = self._blocks, self._w_idx, self._cols
        twin._src, twin._dst, twin._ref_idx = self._src, self._dst, self._ref_idx
        twin._bind(mpc)
        return twin

    @classmethod
    def build(cls, mpc: Any) -> FastPath | None:
        """The fast path of ``mpc``, or None where it does not apply (tip tracking, the naive
        or QP-only modes, gains that couple the axes, a one-sided travel bound)."""
        st = mpc.settings
        if st.naive or st.track != "blocks" or not st.fast_path:
            return None
        try:
            return cls(mpc)
        except _NotBlockwise:
            return None

    def step(self, y_m: np.ndarray, ref_flat: np.ndarray) -> bool:
        """One unconstrained step for measured blocks ``y_m`` (4,) m and the reference
        ``ref_flat`` (the preview rows, flattened); True when it was taken."""
        # array methods and prebuilt views: this runs every control period on small arrays
        # the tracked reference rows go into the controller's own buffer (its r_g, a view of
        # z), so that what reads z after the step (the plan a delay-aware MPC sends) sees them
        ref_flat.take(self._ref_idx, out=self._r_g)
        self._y_part[:] = y_m
        probe = self._probe
        if probe is not None:
            # The row that broke the last step, alone: beyond 1 by more than the rounding of
            # either dot product (|a|.|w| times the bound of a length-n dot's error), the
            # batched product's row is beyond 1 too, and the step would not be taken.
            cols, row, row_abs = probe
            w = self._w_ext.take(cols)
            if abs(row.dot(w)) - 1.0 > self._probe_tol * row_abs.dot(abs(w)):
                self.probe_exits += 1
                return False
        self._w_ext.take(self._w_idx, out=self._w_flat)
        np.matmul(self._blocks, self._w, out=self._out)
        # |row| > 1 as a comparison and a count, not a max(): numpy's float max reduction runs
        # AVX-512 code on CPUs that have it, and the core's clock transition after it slows the
        # MuJoCo step that follows (measured with the bench's paired runs)
        np.abs(self._check, out=self._check_abs)
        over = self._check_over
        if np.count_nonzero(np.greater(self._check_abs, 1.0, out=over)):
            axis, r = divmod(int(over.argmax()), 2 * self._mpc.settings.nc_steps)  # first beyond 1
            row = self._blocks[axis, r]
            self._probe = (self._cols[axis], row, abs(row))
            return False
        self._probe = None
        self._z[self._dst] = self._out_flat.take(self._src)
        return True


def _affine_rows(mpc: Any) -> tuple[np.ndarray, ...]:
    """The step's rows as affine maps of ``w = [z, y, 1]``: the Δu bound rows and the travel
    rows (scaled to [-1, 1]), the new state, first command and disturbance."""
    st = mpc.settings
    nc, ns = st.nc_steps, mpc._ns
    nz = len(mpc._z)
    ncol = nz + 5  # w = [z, y (4), 1]
    y0, one = nz, nz + 4
    u_col = ns + np.arange(4)
    d_col = ns + 4 + np.arange(4)
    # P: w -> [z after the disturbance update (or output write), y, 1]
    P = np.eye(ncol)
    for i in range(4):
        ys = int(mpc._y_slot[i])
        if st.offset_free:
            g = st.disturbance_gain
            row = np.zeros(ncol)
            row[d_col[i]], row[y0 + i], row[ys] = 1.0 - g, g, -g
            P[d_col[i]] = row
        else:
            P[ys] = 0.0
            P[ys, y0 + i] = 1.0
    Kp = np.hstack([mpc._K, np.zeros((mpc._K.shape[0], 5))]) @ P  # dU (4 Nc) from w
    sel_u = np.eye(ncol)[u_col]
    u_new = sel_u + Kp[np.arange(4) * nc]
    A_ext = np.hstack([mpc._A_all, np.zeros((ns, ncol - ns))])
    s_new = A_ext @ P + mpc._B_all @ u_new
    d_new = P[d_col]
    du_max = mpc._du_max
    lo, hi = mpc._u_min, mpc._u_max
    chk_du = Kp / du_max if np.isfinite(du_max) else np.zeros_like(Kp)
    plan = np.repeat(sel_u, nc, axis=0) + np.vstack(
        [np.cumsum(Kp[i * nc : (i + 1) * nc], axis=0) for i in range(4)]
    )
    chk_u = np.zeros_like(plan)
    for i in range(4):
        if np.isfinite(lo[i]) and np.isfinite(hi[i]) and hi[i] > lo[i]:
            c, h = 0.5 * (lo[i] + hi[i]), 0.5 * (hi[i] - lo[i])
            axis_rows = slice(i * nc, (i + 1) * nc)
            chk_u[axis_rows] = plan[axis_rows] / h
            chk_u[axis_rows, one] -= c / h
        elif np.isfinite(lo[i]) or np.isfinite(hi[i]):
            raise _NotBlockwise  # a one-sided travel bound: the controller's own test
    return chk_du, chk_u, s_new, u_new, d_new


class _NotBlockwise(Exception):
    """The step is not a per-axis affine map (internal: the fast path is then not used)."""
