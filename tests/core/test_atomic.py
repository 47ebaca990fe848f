"""The one atomic writer (needlebot.core.atomic): a killed writer's temporary file is cleared, a
running writer's is not."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from needlebot.core import atomic


def _temp(folder, name, pid):
    path = folder / f".{name}.{pid}.abc123_x.tmp.png"
    path.write_bytes(b"partial")
    return path


def test_a_dead_writers_temp_is_removed_a_running_ones_is_kept(tmp_path):
    running = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    try:
        live_tmp = _temp(tmp_path, "plot.png", running.pid)
        dead_tmp = _temp(tmp_path, "plot.png", dead.pid)
        old_format = tmp_path / ".plot.png.abc123_x.tmp.png"  # no writer in the name
        old_format.write_bytes(b"partial")
        assert atomic.remove_stale_temps(tmp_path) == 2
        assert live_tmp.exists() and not dead_tmp.exists() and not old_format.exists()
        # an hour old, it is stale even though its process id is in use
        old = time.time() - atomic.STALE_TEMP_AGE_S - 1
        os.utime(live_tmp, (old, old))
        assert atomic.remove_stale_temps(tmp_path) == 1
        assert not live_tmp.exists()
    finally:
        running.kill()
        running.wait()


def test_a_write_leaves_no_temp_and_names_its_writer(tmp_path, monkeypatch):
    seen = []
    real_replace = os.replace

    def spy(src, dst):
        seen.append(os.path.basename(src))
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    atomic.write_text(tmp_path / "a.txt", "hello")
    assert (tmp_path / "a.txt").read_text() == "hello"
    assert seen and f".a.txt.{os.getpid()}." in seen[0]
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]
