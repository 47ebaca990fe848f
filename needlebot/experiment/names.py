"""The experiment schema's error type and its plain-name check (shared by the schema modules)."""

from __future__ import annotations

import re

from needlebot.core.errors import UserError


class SpecError(UserError):
    """A bad value in an experiment's schema; ``key`` (dotted, relative to the table checked)
    lets the file loader point at the key's line."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(message)


#: A plain name: it names a folder or a file key, so no path separators.
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\Z")


def check_name(name: str, what: str = "name") -> str:
    """``name`` if it is a plain name (letters, digits, ``._-``, no ``/``, not ``..``)."""
    if not _NAME_RE.match(name) or name in (".", ".."):
        raise SpecError(
            what.rsplit(".", 1)[-1],
            f"{what} = {name!r} must be a plain name (letters, digits, '.', '_', '-'; "
            "no '/', no '..', not absolute): it names the output folder",
        )
    return name
