"""The ``needlebot`` command line.

Each subcommand lives in its own module of this package and provides
``add_parser(subparsers) -> argparse.ArgumentParser`` (which sets ``func=run`` as default) and
``run(args) -> int``. Errors are reported by the package's exception tree
(:mod:`needlebot.core.errors`): a ``UserError`` (input the user can fix) is one line on stderr
with exit status 2, a ``RunError`` (a run that could not go on, no headless GL back end) one
line with exit status 1; anything else is a bug and stays a traceback. ``NEEDLEBOT_DEBUG=1``
shows the traceback for every error. SIGTERM is handled as Ctrl-C (exit status 130 after the
workers are stopped). ``--plugin MODULE`` (anywhere on the line, repeatable) and
``NEEDLEBOT_PLUGINS`` import a user's modules first (:mod:`needlebot.core.plugins`).

``MUJOCO_GL`` is checked before anything imports MuJoCo (:mod:`needlebot.core.glenv`): a
command module may define ``renders(args) -> bool``; a command that renders refuses a value it
cannot render with, one that does not ignores it with a warning. Command modules import only the
standard library at their top, so ``needlebot --help`` starts at once.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from needlebot.core import plugins
from needlebot.core.errors import RunError, UserError

#: Subcommand modules, in the order ``needlebot --help`` lists them.
COMMANDS: tuple[str, ...] = ("workspace", "render", "identify", "reach", "experiment", "bench")
COMMANDS += ("tune", "robot", "controller", "igtl", "igtl-session", "ct")


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (exit status 2), pointing to
    ``--help`` for the usage."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="needlebot",
        description="MuJoCo testbed for a 4-DOF parallel biopsy-needle robot.",
    )
    parser.add_argument(
        "--plugin",
        action="append",
        metavar="MODULE",
        help="import MODULE (or a .py file) first: a plug-in that registers controllers; "
        f"repeatable, anywhere on the line; also ${plugins.ENV_VAR} (':' or ',' separated)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f"needlebot.cli.{name.replace('-', '_')}")
        module.add_parser(sub)
    return parser


def _terminate_as_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _check_gl(args: argparse.Namespace) -> None:
    from needlebot.core.glenv import prepare_gl_env

    module = sys.modules.get(f"needlebot.cli.{args.command.replace('-', '_')}")
    renders = getattr(module, "renders", None)
    prepare_gl_env(bool(renders(args)) if renders is not None else False)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        argv, plugin_names = plugins.take_plugin_args(sys.argv[1:] if argv is None else argv)
    except UserError as exc:
        print(f"needlebot: error: {exc}", file=sys.stderr)
        return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = bool(os.environ.get("NEEDLEBOT_DEBUG"))
    previous = signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    try:
        _check_gl(args)
        plugins.load_plugins(plugins.names_from_env(os.environ.get(plugins.ENV_VAR)) + plugin_names)
        return int(args.func(args) or 0)
    except UserError as exc:
        if debug:
            raise
        print(f"needlebot {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except RunError as exc:
        if debug:
            raise
        print(f"needlebot {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        from needlebot.core.outputs import disk_full, disk_full_message

        if debug or not disk_full(exc):
            raise
        from needlebot.core.atomic import remove_pending_temps

        remove_pending_temps()
        print(f"needlebot {args.command}: error: {disk_full_message(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        from needlebot.core.atomic import remove_pending_temps

        remove_pending_temps()
        print(f"needlebot {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
