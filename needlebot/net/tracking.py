"""Tracking figures of a run over the wire: the robot's samples against the reference, on a
given time base (the controller's clock by its estimate, or the machine's shared clock)."""

from __future__ import annotations

import numpy as np


def ya_error_std_cm(
    t_ref_s: np.ndarray, reference_m: np.ndarray, t_s: np.ndarray, blocks_m: np.ndarray
) -> float:
    """Sample std (cm) of the y_a error (reference - block) of the samples ``blocks_m`` (M, 4)
    at ``t_s`` (M,) (s) within the reference's span, the reference (N, 4) at ``t_ref_s`` (N,)
    interpolated to them; nan with fewer than 2 samples."""
    keep = (t_s >= t_ref_s[0]) & (t_s <= t_ref_s[-1])
    if np.count_nonzero(keep) < 2:
        return float("nan")
    ref = np.interp(t_s[keep], t_ref_s, reference_m[:, 1])
    return float(np.std(ref - blocks_m[keep, 1], ddof=1) * 100.0)


def tracking_figures(t_ref_s: np.ndarray, reference_m: np.ndarray, rx: np.ndarray) -> dict:
    """``ya_error_std_cm`` of the received rows ``rx`` (see
    :meth:`~needlebot.net.controller_log.ControllerRecord.rx_array`), timed by the controller's
    clock estimate, each robot sample once."""
    _, first = np.unique(rx[:, 1], return_index=True)
    rows = rx[np.sort(first)]
    rows = rows[np.argsort(rows[:, 0])]
    return {
        "ya_error_std_cm": ya_error_std_cm(t_ref_s, reference_m, rows[:, 0], rows[:, 2:6]),
        "samples_received": int(len(rows)),
    }


def true_tracking_cm(controller_npz: dict, robot_npz: dict) -> float:
    """The y_a error std (cm) on the machine's shared monotonic clock: the robot's samples
    (its log's ``monotonic_s``) against the reference of the controller's log (its t = 0 at
    ``origin_monotonic_s``). Only for two processes on one machine."""
    t_ref = np.asarray(controller_npz["t_s"])
    ref = np.asarray(controller_npz["reference_m"])
    t = np.asarray(robot_npz["monotonic_s"]) - float(controller_npz["origin_monotonic_s"])
    return ya_error_std_cm(t_ref, ref, t, np.asarray(robot_npz["blocks_m"]))
