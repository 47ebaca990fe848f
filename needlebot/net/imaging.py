"""The imaging measurement over UDP: the robot's scanner and the controller's inbox of images.

The robot captures a tip image every ``period_s`` of its own clock (on the physics grid of the
session, from its first step), with the simulated loop's source and noise model
(:func:`~needlebot.loop.imaging.tip_imaging`), and holds each back ``delay_s`` before it sends
it, as a scanner's reconstruction would (:class:`RobotImaging`); a CT image is reconstructed
in a thread of its own, off the physics' (an image not ready by its due step goes when it is
ready). The controller keeps what
arrives and hands the newest image not handed on yet to its controller as
``Measurement.tip_m`` at the next control instant (:class:`ImageInbox`).
"""

from __future__ import annotations

import math
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np

from needlebot.loop.imaging import tip_imaging
from needlebot.loop.params import ImagingParams
from needlebot.net.wire import Image


class RobotImaging:
    """The robot's scanner on the physics grid of ``dt_s`` (s); ``seed`` seeds the image noise
    (a stream of its own, not the encoders')."""

    def __init__(self, params: ImagingParams, dt_s: float, seed: int) -> None:
        self.period_steps = max(int(round(params.period_s / dt_s)), 1)
        self.delay_steps = max(int(round(params.delay_s / dt_s)), 0)
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
        self._source = tip_imaging(params, rng, seed)
        # one worker: the images are made in capture order (the CT noise is seeded per image)
        slow = params.source == "ct"
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="imaging") if slow else None
        self._held: deque[tuple[int, float, Future[np.ndarray] | np.ndarray]] = deque()
        self.captured = 0

    def reset(self) -> None:
        """A new session: its images start at its step 0; none of the old one is sent."""
        self._held.clear()

    def close(self) -> None:
        """Stop the reconstruction thread (an image under way is dropped)."""
        if self._worker is not None:
            self._worker.shutdown(wait=False, cancel_futures=True)

    def captures(self, step: int) -> bool:
        """Whether an image is taken at physics step ``step`` of the session."""
        return step % self.period_steps == 0

    def capture(self, step: int, t_s: float, tip_m: np.ndarray, blocks_m: np.ndarray) -> None:
        """Take the image of the tip ``tip_m`` (3,) m (blocks ``blocks_m`` (4,) m) at step
        ``step``, robot time ``t_s`` (s); it is due ``delay_steps`` later."""
        tip, blocks = np.array(tip_m, dtype=float), np.array(blocks_m, dtype=float)
        if self._worker is not None:
            seen: Future[np.ndarray] | np.ndarray = self._worker.submit(
                self._source.measure, tip, blocks
            )
        else:
            seen = np.asarray(self._source.measure(tip, blocks), dtype=float)
        self._held.append((step + self.delay_steps, t_s, seen))
        self.captured += 1

    def due(self, step: int) -> list[Image]:
        """The images to send at step ``step`` (captured at least the delay before it, and
        reconstructed)."""
        out = []
        while self._held and self._held[0][0] <= step:
            _, t_s, seen = self._held[0]
            if isinstance(seen, Future):
                if not seen.done():
                    break
                seen = np.asarray(seen.result(), dtype=float)
            self._held.popleft()
            out.append(Image(t_s, seen))
        return out

    def next_step(self, step: int) -> int:
        """The first step after ``step`` at which an image is taken or due (a chunk of physics
        steps ends there)."""
        nxt = (step // self.period_steps + 1) * self.period_steps
        if self._held:  # one still being reconstructed past its due step: look again next step
            nxt = min(nxt, max(self._held[0][0], step + 1))
        return nxt


class ImageInbox:
    """The controller's images of one run (from its first control instant): each row is (run
    time of the capture by the clock estimate, capture on the robot's clock, arrival (run
    time), the instant it was handed to the controller (nan: not handed on), tip (3,)), s and
    m."""

    def __init__(self) -> None:
        self.rows: list[list[float]] = []
        self.seqs: set[int] = set()
        self._newest_seq = -1
        self._newest_row = -1
        self._handed_seq = -1

    def receive(self, seq: int, image: Image, captured_tau_s: float, arrival_tau_s: float) -> None:
        """Image ``seq`` arrived at ``arrival_tau_s``; captured at ``captured_tau_s`` (run time
        by the clock estimate, s)."""
        self.seqs.add(seq)
        self.rows.append([captured_tau_s, image.captured_s, arrival_tau_s, math.nan, *image.tip_m])
        if seq > self._newest_seq:
            self._newest_seq, self._newest_row = seq, len(self.rows) - 1

    def take(self, tau_s: float) -> np.ndarray | None:
        """The tip (3,) m of the newest image not handed on yet, handed on at run time
        ``tau_s`` (s), or None (no new image since the last instant)."""
        if self._newest_seq <= self._handed_seq:
            return None
        self._handed_seq = self._newest_seq
        row = self.rows[self._newest_row]
        row[3] = tau_s
        return np.array(row[4:7])

    def array(self) -> np.ndarray:
        """(M, 7) every image received, in arrival order (the columns of the class docstring)."""
        return np.asarray(self.rows, dtype=float).reshape(-1, 7)

    def summary(self) -> dict[str, Any]:
        """``received``, ``lost`` (sequence gaps), ``handed`` (to the controller) and the age
        at hand-over, capture to instant (ms, median; None without one)."""
        seqs = self.seqs
        rows = self.array()
        handed = rows[~np.isnan(rows[:, 3])]
        age = handed[:, 3] - handed[:, 0]
        return {
            "received": len(rows),
            "lost": (max(seqs) - min(seqs) + 1 - len(seqs)) if seqs else 0,
            "handed": len(handed),
            "age_median_ms": float(np.median(age)) * 1e3 if len(age) else None,
        }
