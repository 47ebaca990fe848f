"""Correspondence of found markers to the model by their pairwise distances alone.

Every assignment of found points to model markers (or to none) whose pairwise distances agree
with the model's within ``tol_mm`` is a candidate; the one matching the most markers wins. Two
different assignments of that size are an ambiguous match and are refused.
"""

from __future__ import annotations

import numpy as np

from needlebot.core.errors import UserError

#: Default distance tolerance (mm): well above the localisation error, well below half the
#: smallest gap between two of the model's pairwise distances (SPEC §8: 5 mm).
DEFAULT_TOL_MM = 1.5


def match_by_distances(
    found_mm: np.ndarray, model_mm: np.ndarray, tol_mm: float = DEFAULT_TOL_MM
) -> dict[int, int]:
    """Map found-point index -> model index, for the largest distance-consistent assignment.

    Raises:
        UserError: two different assignments of the largest size, 3 or more (an ambiguous
            match; fewer than 3 cannot register anyway and are returned as found).
    """
    found = np.asarray(found_mm, dtype=float)
    model = np.asarray(model_mm, dtype=float)
    dfound = np.linalg.norm(found[:, None] - found[None], axis=-1)
    dmodel = np.linalg.norm(model[:, None] - model[None], axis=-1)
    n = len(found)
    best: list[dict[int, int]] = []
    best_size = 0
    current: dict[int, int] = {}

    def search(i: int) -> None:
        nonlocal best, best_size
        if len(current) + (n - i) < best_size:
            return
        if i == n:
            if len(current) > best_size:
                best_size, best = len(current), [dict(current)]
            elif len(current) == best_size and current:
                best.append(dict(current))
            return
        used = set(current.values())
        for label in range(len(model)):
            if label in used:
                continue
            if all(abs(dfound[i, f] - dmodel[label, m]) <= tol_mm for f, m in current.items()):
                current[i] = label
                search(i + 1)
                del current[i]
        search(i + 1)

    search(0)
    if best_size < 3:
        return best[0] if best else {}  # too few to register: the caller says so
    if len(best) > 1:
        raise UserError(
            f"ambiguous fiducial match: {len(best)} different assignments of {best_size} markers "
            f"agree with the model's distances within {tol_mm:g} mm"
        )
    return best[0]
