"""The code fingerprint: the same for the same sources and libraries, another when a source
file or a library's version changes; computed once per process."""

from __future__ import annotations

import importlib.metadata

import pytest

from needlebot.core import fingerprint


@pytest.fixture()
def sources(tmp_path, monkeypatch):
    """A package folder of two modules in place of needlebot's (the cache cleared around)."""
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    (tmp_path / "notes.txt").write_text("not a source")
    monkeypatch.setattr(fingerprint, "_PACKAGE_DIR", tmp_path)
    fingerprint.code_fingerprint.cache_clear()
    yield tmp_path
    fingerprint.code_fingerprint.cache_clear()


def fresh() -> str:
    fingerprint.code_fingerprint.cache_clear()
    return fingerprint.code_fingerprint()


def test_the_same_sources_give_the_same_fingerprint_and_it_is_cached(sources):
    first = fingerprint.code_fingerprint()
    assert len(first) == 64 and fresh() == first
    (sources / "a.py").write_text("x = 3\n")
    assert fingerprint.code_fingerprint() == first  # cached: the sources at the first call


def test_a_source_change_changes_it(sources):
    first = fresh()
    (sources / "sub" / "b.py").write_text("y = 3\n")
    assert fresh() != first
    (sources / "sub" / "b.py").write_text("y = 2\n")
    assert fresh() == first
    (sources / "notes.txt").write_text("edited")  # not Python: not part of it
    assert fresh() == first
    (sources / "sub" / "b.py").rename(sources / "b.py")  # a moved module
    assert fresh() != first


def test_a_library_version_changes_it(sources, monkeypatch):
    first = fresh()
    real = importlib.metadata.version

    def version(name: str) -> str:
        return "0.0.1" if name == "scipy" else real(name)

    monkeypatch.setattr(importlib.metadata, "version", version)
    assert fresh() != first
