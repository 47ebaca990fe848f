"""The package's one exception tree.

- :class:`NeedlebotError`: the root; anything needlebot raises on purpose derives from it.
- :class:`UserError`: input the user can fix (a typo in an experiment file, an unreachable
  target, a bad command-line value). The command line prints its message on one line and exits
  with status 2. It is also a ``ValueError`` so that callers of the library API may catch it as
  one.
- :class:`RunError`: a run that could not go on for a physical or numerical reason the user did
  not type (a diverging plant, a controller that failed); the CLI reports it on one line with
  exit status 1.

Anything else escaping a command is a bug and stays a traceback (exit 1).
"""

from __future__ import annotations


class NeedlebotError(Exception):
    """Root of every exception needlebot raises on purpose."""


class UserError(NeedlebotError, ValueError):
    """A problem with the user's input; the message names what is wrong and the limit."""


class RunError(NeedlebotError, RuntimeError):
    """A run stopped for a reason that is not a bug and not a typing error of the user's."""


__all__ = ["NeedlebotError", "RunError", "UserError"]
