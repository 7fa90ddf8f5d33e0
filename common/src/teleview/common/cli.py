"""The ``teleview`` command: one entry point, a subcommand per job.

Each portion registers its subcommands through an entry point of the ``teleview.commands`` group (a
``register(groups)`` function, named in ``pyproject.toml``), so ``common`` lists none of them; heavy
imports happen inside each command's ``run`` so ``teleview --help`` stays quick.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from importlib.metadata import entry_points
from typing import TypedDict

from teleview.common import lifeline
from teleview.common.config import ConfigError, UsageError

#: The entry-point group in which each portion names its ``register(groups)`` (see ``pyproject.toml``).
COMMANDS_GROUP = "teleview.commands"

Runner = Callable[[argparse.Namespace], int]
log = logging.getLogger("teleview")


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults in the help, except "None" and "[]": a flag whose default is the config's says so."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default == []:
            return action.help
        return super()._get_help_string(action)


class Groups:
    """Two-level subcommands (``teleview eval prediction``) and one-level ones (``teleview onboard``)."""

    def __init__(self, root: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
        self._root = root
        self._groups: dict[str, argparse._SubParsersAction[argparse.ArgumentParser]] = {}

    def group(self, name: str, help_text: str) -> argparse._SubParsersAction[argparse.ArgumentParser]:
        if name not in self._groups:
            parser = self._root.add_parser(name, help=help_text, description=help_text)
            self._groups[name] = parser.add_subparsers(title="commands", metavar="COMMAND", required=True)
        return self._groups[name]

    def command(
        self, group: str | None, name: str, help_text: str, runner: Runner, *, group_help: str = ""
    ) -> argparse.ArgumentParser:
        where = self._root if group is None else self.group(group, group_help)
        parser = where.add_parser(
            name,
            help=help_text,
            description=help_text,
            formatter_class=_Help,
        )
        parser.set_defaults(run=runner)
        return parser


def add_config_argument(parser: argparse.ArgumentParser, section: str | None = None) -> None:
    """``--config FILE``: the rig YAML (no file: the simulated seed rig), with ``section`` the part of it
    whose keys this command's flags override."""
    where = f"; this command reads its {section}: section, which its flags override" if section else ""
    parser.add_argument(
        "--config", metavar="FILE", help=f"rig YAML (default: the built-in simulated rig){where}"
    )


def config_default(section: object, field: str) -> str:
    """``(default: the config's, VALUE)`` for the help of a flag that overrides ``section.field``."""
    value = getattr(section, field)
    if isinstance(value, tuple):
        value = "x".join(map(str, value)) if len(value) == 2 else ",".join(f"{v:g}" for v in value)
    return f"(default: the config's, {value})"


def add_network_arguments(parser: argparse.ArgumentParser, *, serves: str = "vehicle") -> None:
    """The Zenoh endpoints, a Zenoh configuration file and the id of what the service serves (``serves``:
    "vehicle" or "cell"), as every networked command takes them."""
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to (repeatable)",
    )
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on (repeatable)",
    )
    parser.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="a Zenoh JSON5 configuration (TLS, access, tuning) under teleview's own settings: the "
        "endpoints and mode above win when given, scouting stays off",
    )
    parser.add_argument(
        "--id",
        metavar="ID",
        help=f"the {serves}'s id in the key expressions (default: the config's)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")


class Network(TypedDict):
    """The Zenoh settings of :func:`add_network_arguments`, as every service takes them."""

    connect: list[str]
    listen: list[str]
    zenoh_config: str | None


def network(args: argparse.Namespace) -> Network:
    """The Zenoh settings of :func:`add_network_arguments`, as a service's keyword arguments."""
    return Network(connect=args.connect, listen=args.listen, zenoh_config=args.zenoh_config)


class ThreadFailed(RuntimeError):
    """One of a service's threads ended with an exception: the service stops rather than run without it."""


class ServiceStop(threading.Event):
    """Set to stop a service; ``failure`` says which of its threads failed, if that is why."""

    failure: str | None = None


def wait_for_signal() -> ServiceStop:
    """An event set by SIGINT or SIGTERM, for services that run until stopped; also set when the process
    that started this one (``teleview demo``) is gone (:mod:`teleview.common.lifeline`), or when one of
    the process's threads ends with an exception (logged with its traceback; :func:`block_until` then
    raises :class:`ThreadFailed`) — a service whose render or decode thread died must not look alive."""
    stop = ServiceStop()

    def handler(signum: int, _frame: object) -> None:
        stop.set()

    def thread_failed(args: threading.ExceptHookArgs) -> None:
        name = args.thread.name if args.thread is not None else "?"
        exc = (args.exc_type, args.exc_value or args.exc_type(), args.exc_traceback)
        log.error("thread %s failed; stopping", name, exc_info=exc)
        if stop.failure is None:
            stop.failure = f"thread {name} failed: {args.exc_type.__name__}: {args.exc_value}"
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    threading.excepthook = thread_failed
    lifeline.watch_parent(stop.set)
    return stop


def block_until(stop: threading.Event) -> None:
    """Tell a parent that waits for it that this service is up, then return once ``stop`` is set; raise
    :class:`ThreadFailed` if it was set because a thread failed.

    A signal taken by one of Zenoh's threads does not interrupt a wait in the main thread, so the main
    thread wakes twice a second to let Python run the pending handler."""
    lifeline.notify_ready()
    while not stop.wait(0.5):
        pass
    if isinstance(stop, ServiceStop) and stop.failure is not None:
        raise ThreadFailed(stop.failure)


def device_flag(parse: Callable[[str], object]) -> Callable[[str], object]:
    """An argparse ``type`` of a device flag's parser (``--robot ur:HOST``): its ValueError is the flag's."""

    def flag(text: str) -> object:
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return flag


def size_argument(text: str) -> tuple[int, int]:
    """Parse ``WIDTHxHEIGHT``."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1280x720, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"size {text!r} out of range (16..8192 per side)")
    return w, h


def within(flag: str, value: float, low: float, high: float, unit: str = "") -> None:
    """:class:`UsageError` naming ``flag`` unless ``low <= value <= high``."""
    if not low <= value <= high:
        raise UsageError(
            f"{flag} must be within {low:g}..{high:g}{f' {unit}' if unit else ''}, got {value:g}"
        )


def size_text(text: str) -> str:
    """``WIDTHxHEIGHT`` checked as :func:`size_argument` does, kept as text (passed on to a child)."""
    width, height = size_argument(text)
    return f"{width}x{height}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="teleview",
        description="Seeing and acting through delay: predictive display for a PTZ + omni camera rig.",
    )
    root = parser.add_subparsers(title="commands", metavar="COMMAND", required=True)
    groups = Groups(root)
    registers = sorted(entry_points(group=COMMANDS_GROUP), key=lambda ep: ep.name)
    if not registers:
        raise SystemExit(
            f"teleview: error: no commands registered under the entry points {COMMANDS_GROUP!r}: "
            "is teleview installed (pip install -e .)?"
        )
    for entry in registers:
        entry.load()(groups)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # Services mix CPU-bound threads (rendering, coding) with ones that must answer at once (commands,
    # attitude); a 1 ms GIL switch interval (default 5 ms) keeps the latter from queueing behind the former.
    sys.setswitchinterval(0.001)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args))
    except (ConfigError, UsageError) as exc:
        print(f"teleview: error: {exc}", file=sys.stderr)
        return 2
    except ThreadFailed as exc:
        print(f"teleview: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("teleview: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
