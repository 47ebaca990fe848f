"""The executors hand each value on and keep none: a study's results do not pile up in the
process that runs it."""

from __future__ import annotations

import gc
import weakref

from needlebot.jobs.executors import InlineExecutor, PoolExecutor


class Box:
    """A value that can be watched (weakref) once the pool has unpickled it here."""

    def __init__(self, n: int) -> None:
        self.data = bytes(n)


def boxed(n: int) -> Box:
    return Box(n)


def _values_dropped(executor) -> list[bool]:
    """Per completion after the first: whether every value handed on before it is gone."""
    refs: list[weakref.ref] = []
    dropped = []
    calls = [(1000 + i,) for i in range(5)]
    with executor:
        for _, value, error in executor.run(boxed, calls, [f"c{i}" for i in range(5)]):
            assert error is None
            refs.append(weakref.ref(value))
            del value
            gc.collect()
            if len(refs) > 1:  # the generator may still hold the latest
                dropped.append(all(r() is None for r in refs[:-1]))
    return dropped


def test_the_pool_keeps_no_value_it_handed_on():
    assert all(_values_dropped(PoolExecutor(2)))


def test_inline_keeps_no_value_it_handed_on():
    assert all(_values_dropped(InlineExecutor()))
