"""The ``needlebot`` command line.

Each subcommand lives in its own module under :mod:`needlebot.commands` and provides
``add_parser(subparsers) -> argparse.ArgumentParser`` (which sets ``func=run`` as default) and
``run(args) -> int``. Errors the user can fix (bad target, malformed file) are raised as
:class:`UsageError`/``ValueError`` and printed as one line on stderr with exit status 2
(``NEEDLEBOT_DEBUG=1`` shows the traceback instead).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

#: Subcommand modules, in the order ``needlebot --help`` lists them.
COMMANDS: tuple[str, ...] = ("workspace", "render", "identify", "reach", "experiment", "bench")
COMMANDS += ("tune",)


class UsageError(ValueError):
    """A problem with the user's input; reported on one line, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="needlebot",
        description="MuJoCo testbed for a 4-DOF parallel biopsy-needle robot.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f"needlebot.commands.{name}")
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UsageError, ValueError) as exc:
        # ValueError covers UnreachableError and config errors: the user's input, not a bug.
        # NEEDLEBOT_DEBUG=1 shows the traceback instead.
        if os.environ.get("NEEDLEBOT_DEBUG"):
            raise
        print(f"needlebot {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        # no headless GL backend: the message names the Debian packages to install
        from needlebot.render import GLBackendError

        if not isinstance(exc, GLBackendError):
            raise
        print(f"needlebot {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"needlebot {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
