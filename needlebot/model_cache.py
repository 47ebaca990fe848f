"""Where identified models are cached between commands (``needlebot reach`` identifies the plant
once per plant configuration, then reuses the model)."""

from __future__ import annotations

import os
from pathlib import Path

#: Environment variable overriding the cache folder.
CACHE_ENV = "NEEDLEBOT_CACHE_DIR"


def cache_root() -> Path:
    """``$NEEDLEBOT_CACHE_DIR``, else ``$XDG_CACHE_HOME/needlebot``, else ``~/.cache/needlebot``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "needlebot"


def cache_dir(key: str) -> Path:
    """The cache folder of one plant configuration (``key``: a stable hash of it)."""
    return cache_root() / "models" / key[:16]
