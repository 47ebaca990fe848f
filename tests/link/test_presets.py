"""Named link presets."""

import pytest

from needlebot.core.errors import UserError
from needlebot.link import PRESETS, LinkParams, preset
from needlebot.link.presets import constant


def test_every_preset_builds():
    for name in PRESETS:
        assert isinstance(preset(name), LinkParams)


def test_constant_is_the_papers_transport_delay():
    link = constant(250.0)
    assert link.uplink.delay_ms == 250.0 and link.uplink.jitter == "none"
    assert link.uplink.loss == 0 and link.uplink.burst_loss == 0
    assert link.downlink.delay_ms == 0


def test_scenario_presets_carry_their_named_figures():
    j = preset("jittery-250").uplink
    assert (j.delay_ms, j.jitter, j.jitter_ms, j.loss) == (250.0, "uniform", 50.0, 0.01)
    b = preset("bursty-150").uplink
    assert (b.delay_ms, b.burst_loss) == (150.0, 0.05)
    d = preset("drift-100-300").uplink
    assert (d.base_delay_ms(0.0), d.base_delay_ms(10.0)) == (100.0, 300.0)
    t = preset("transatlantic")
    # Lindbergh's 155 ms mean round trip: minimum + mean gamma tail, both ways
    mean_way = t.uplink.delay_ms + t.uplink.jitter_ms * t.uplink.gamma_shape**0.5
    assert 2 * mean_way == pytest.approx(155.0, abs=0.5)


def test_unknown_preset_names_the_choices():
    with pytest.raises(UserError, match="jittery-250"):
        preset("wifi")
