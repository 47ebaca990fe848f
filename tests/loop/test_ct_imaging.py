"""``[loop.imaging] source = "ct"``: the tip found in a CT slab of the needle, at the imaging
rate and delay, within the image's error of the true tip."""

from __future__ import annotations

import numpy as np
import pytest

from needlebot.core.errors import UserError
from needlebot.loop import ImagingParams, LoopParams, run_loop
from needlebot.loop.reference import paper_sines, sample_times
from needlebot.plant import Plant

#: Tip error of one image of the default slab (0.78 x 0.78 x 1 mm voxels), per image and mean
#: over the run (mm): well under a voxel.
MAX_ERROR_MM = 0.35
MAX_MEAN_ERROR_MM = 0.2


class Recorder:
    """Open loop: sends the reference and keeps every measurement."""

    name = "recorder"
    preview_steps = 1

    def __init__(self, m_per_rad):
        self.m_per_rad = m_per_rad
        self.seen = []

    def reset(self, measurement, u0_rad):
        pass

    def step(self, measurement, reference_m):
        self.seen.append(measurement)
        return reference_m[0] / self.m_per_rad

    def stats(self):
        return {}


@pytest.fixture(scope="module")
def plant():
    return Plant()


@pytest.mark.slow
def test_ct_images_show_the_tip_at_their_rate_and_delay(plant):
    ctrl = Recorder(plant.m_per_rad)
    imaging = ImagingParams(enabled=True, period_s=0.1, delay_s=0.03, source="ct")
    t = sample_times(0.6, 0.01)
    ref = paper_sines(t, amplitude_m=0.005)
    log = run_loop(plant, ctrl, ref, LoopParams(duration_s=0.6, imaging=imaging))
    got = [(m.time_s, m.tip_m) for m in ctrl.seen if m.tip_m is not None]
    times = np.array([g[0] for g in got])
    np.testing.assert_allclose(times, [0.03, 0.13, 0.23, 0.33, 0.43, 0.53])
    captured = np.round((times - 0.03) / 0.01).astype(int)
    truth = log.tip_m[captured]
    assert np.ptp(truth, axis=0).max() > 1e-3  # the needle moved between images
    err_mm = np.linalg.norm(np.array([g[1] for g in got]) - truth, axis=1) * 1e3
    assert err_mm.max() < MAX_ERROR_MM and err_mm.mean() < MAX_MEAN_ERROR_MM
    assert err_mm.min() > 1e-4  # an image, not a copy of the truth
    print(f"CT-fed tip error: mean {err_mm.mean():.3f} mm, max {err_mm.max():.3f} mm")


def test_an_unknown_imaging_source_is_refused():
    with pytest.raises(UserError, match="imaging.source = 'mri' must be one of noise, ct"):
        ImagingParams(source="mri")
    with pytest.raises(UserError, match="slab_up_mm"):
        ImagingParams(source="ct", slab_up_mm=5.0)
