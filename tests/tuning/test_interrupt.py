"""A tune's Ctrl-C and SIGTERM are taken at a safe point (needlebot.tuning.interrupt)."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from needlebot.tuning.interrupt import checkpoint, deferred_interrupts, stop_when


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


def test_stop_when_raises_at_the_checkpoint_of_its_own_thread_only():
    stop = threading.Event()
    other: list[BaseException | None] = []

    def elsewhere() -> None:
        try:
            checkpoint()
            other.append(None)
        except BaseException as exc:  # noqa: BLE001 - recorded for the assertion
            other.append(exc)

    with stop_when(stop.is_set):
        checkpoint()  # not requested yet
        stop.set()
        thread = threading.Thread(target=elsewhere)
        thread.start()
        thread.join()
        with pytest.raises(KeyboardInterrupt):
            checkpoint()
    assert other == [None]  # another thread's checkpoint does not see this thread's predicate
    checkpoint()  # the predicate is gone with the block
