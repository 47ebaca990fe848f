"""The fingerprint of the code that computes a result: needlebot's Python sources and the
versions of the numerical libraries. Two processes with the same fingerprint give the same
result for the same case; a stored result (a case's record, an identified model) carries the
fingerprint of the code that computed it, and one computed by other code is not reused.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
from pathlib import Path

#: Libraries whose version can change a case's figures.
LIBRARIES = ("numpy", "scipy", "mujoco", "daqp", "osqp", "qpsolvers", "filterpy")
#: What differs when two fingerprints do, for messages.
WHAT_DIFFERS = "needlebot sources or numerical libraries differ"
#: needlebot's package folder.
_PACKAGE_DIR = Path(__file__).resolve().parents[1]


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 (hex) of needlebot's Python sources (relative path and bytes of every ``.py``
    file, in sorted order) and the versions of :data:`LIBRARIES` here. Computed once per
    process (the sources as they were at the first call)."""
    digest = hashlib.sha256()
    for path in sorted(_PACKAGE_DIR.rglob("*.py")):
        digest.update(path.relative_to(_PACKAGE_DIR).as_posix().encode())
        digest.update(path.read_bytes())
    for name in LIBRARIES:
        try:
            digest.update(f"{name}={importlib.metadata.version(name)}".encode())
        except importlib.metadata.PackageNotFoundError:
            digest.update(f"{name}=none".encode())
    return digest.hexdigest()
