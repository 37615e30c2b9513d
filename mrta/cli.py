"""The ``mrta`` command line. Each subcommand is a module of ``mrta.commands`` with
``add_parser(subparsers)``; it sets ``func(args) -> int`` on its parser.

Errors are one line on stderr, never a traceback (``--debug`` or ``MRTA_DEBUG=1`` adds it):

- a ``ValueError`` (bad input, a refused file): ``mrta CMD: error: ...``, exit status 2;
- an ``OSError`` (a disk full, a folder that cannot be written): ``mrta CMD: error: PATH:
  reason``, exit status 1;
- standard output closed early (``mrta plugins --json | head -1``): no message, exit status
  141 (128 + SIGPIPE), as other command-line tools do;
- Ctrl-C: ``mrta CMD: interrupted``, exit status 130.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import select
import sys
import traceback

import mrta.commands

#: Exit status when standard output is closed under us (128 + SIGPIPE, what a shell reports for
#: a tool killed by a broken pipe).
EXIT_BROKEN_PIPE = 141


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mrta", description="Multi-robot task allocation by maximum-weight bigraph matching."
    )
    parser.add_argument("--version", action="version", version=f"mrta {mrta.__version__}")
    parser.add_argument(
        "--debug",
        action="store_true",
        help="print the full traceback of an error (also: MRTA_DEBUG=1)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(mrta.commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"mrta.commands.{info.name}")
        module.add_parser(sub)
    return parser


def debugging(args: argparse.Namespace | None = None) -> bool:
    """Whether errors should show their traceback (``--debug`` or ``MRTA_DEBUG`` set, not 0)."""
    flag = os.environ.get("MRTA_DEBUG", "").strip().lower()
    return bool(getattr(args, "debug", False)) or flag not in ("", "0", "false", "no")


def describe_os_error(exc: OSError) -> str:
    """One line for an OSError: ``PATH: reason`` (both paths for a rename)."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is None:
        return reason
    if exc.filename2 is not None:
        return f"{exc.filename} -> {exc.filename2}: {reason}"
    return f"{exc.filename}: {reason}"


def _stdout_is_broken() -> bool:
    """True if standard output's reader has gone (a pipe whose other end is closed).

    A BrokenPipeError from elsewhere (a pipe to a worker process) is an error to report, not
    a reader that stopped reading; where stdout is not a real file it is taken to be stdout.
    """
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return True
    if not hasattr(select, "poll"):
        return True
    poller = select.poll()
    poller.register(fd, select.POLLOUT)
    return any(event & (select.POLLERR | select.POLLHUP) for _, event in poller.poll(0))


def _silence_stdout() -> None:
    """Point standard output at the null device, so that the interpreter's last flush does not
    print a second BrokenPipeError."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return  # not a real file (captured): nothing will be flushed at exit
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
    finally:
        os.close(devnull)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    where = f"mrta {args.command}"
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the handlers, not at exit
        return code
    except BrokenPipeError as exc:
        if _stdout_is_broken():
            _silence_stdout()
            return EXIT_BROKEN_PIPE
        if debugging(args):
            traceback.print_exc()
        print(f"{where}: error: {describe_os_error(exc)}", file=sys.stderr)
        return 1
    except ValueError as exc:
        if debugging(args):
            traceback.print_exc()
        print(f"{where}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if debugging(args):
            traceback.print_exc()
        print(f"{where}: error: {describe_os_error(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{where}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
