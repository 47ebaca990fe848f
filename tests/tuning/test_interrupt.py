"""A tune's Ctrl-C and SIGTERM are taken at a safe point (needlebot.tuning.interrupt)."""

from __future__ import annotations

import os
import signal

import pytest

from needlebot.tuning.interrupt import checkpoint, deferred_interrupts


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_is_raised_at_the_checkpoint_not_where_it_lands(signum):
    before = signal.getsignal(signum)
    reached = False
    with pytest.raises(KeyboardInterrupt):
        with deferred_interrupts():
            os.kill(os.getpid(), signum)
            reached = True  # the signal did not raise here
            checkpoint()
    assert reached
    assert signal.getsignal(signum) == before  # the handlers are given back
    checkpoint()  # the request is gone with the block


def test_a_request_after_the_last_checkpoint_is_raised_at_the_end():
    with pytest.raises(KeyboardInterrupt):
        with deferred_interrupts():
            checkpoint()
            os.kill(os.getpid(), signal.SIGINT)
    with deferred_interrupts():
        checkpoint()  # nothing requested: nothing raised
