"""The `phongfit` command: argument parsing and messages only; the work is the API's.

`COMMANDS` names each command's module (as pip's `commands/__init__.py` does): its `add(parser)`
declares its flags, the files they name (`inputs` and `outputs`, option: kind, for `_checks`),
and its description; its `run(args)` does the work and returns the exit status. `main` checks
the files, runs the command, and turns what it refuses and a Ctrl-C into a message and an exit
status, here and nowhere else (docs/errors.md)."""

import argparse
import importlib
import os
import signal
import sys
import threading
from typing import NamedTuple

from .. import _writes
from .._errors import ArgumentError, PhongfitError
from ._checks import check_files
from ._flags import FLAGS as FLAGS


class CommandInfo(NamedTuple):
    module: str  # in this package
    summary: str  # the line `phongfit --help` gives it


COMMANDS = {
    "render": CommandInfo("render", "render a scene file to an image"),
    "demo": CommandInfo("demo", "render the built-in ShadedCylinder and fit its light"),
    "fit": CommandInfo("fit", "fit lights and materials to target images"),
    "fit-batch": CommandInfo(
        "fit_batch", "fit the --free values of each row of a manifest, resumably, here or on a Dask cluster"
    ),
    "explain": CommandInfo("explain", "say which one group of lighting values turns SCENE's render into TARGET"),
    "quiz": CommandInfo("quiz", "answer the lecture's quiz on the ShadedCylinder (or --scene) by computation"),
    "check-grads": CommandInfo("check_grads", "check the image's derivatives against finite differences"),
    "sensitivity": CommandInfo("sensitivity", "show what each lighting value does to the image"),
    "bench": CommandInfo("bench", "measure phongfit's speed against NumPy and Mesa's llvmpipe"),
    "lab": CommandInfo("lab", "the lighting lab: every GL value of a scene at hand in a web page"),
}

# a command refused: its message on one line, this exit status, nothing written
BAD_INPUT = 2
# a Ctrl-C: 128 + SIGINT, as a shell reports a process that SIGINT ended
INTERRUPTED = 130


def command(name: str):
    """The module of the command `name` (a key of `COMMANDS`)."""
    return importlib.import_module(f".{COMMANDS[name].module}", __name__)


class _Version(argparse.Action):
    """--version: the installed package's version, looked up only when asked for."""

    def __call__(self, parser, namespace, values, option_string=None):
        from importlib.metadata import version

        print(f"phongfit {version('phongfit')}")
        parser.exit()


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="phongfit",
        description="OpenGL's fixed-function lighting, exact and differentiable: render scenes "
        "and fit lights and materials to images.",
    )
    parser.add_argument("--version", action=_Version, nargs=0, help="print phongfit's version and exit")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, info in COMMANDS.items():
        command(name).add(commands.add_parser(name, help=info.summary))
    return parser


def _run(argv: list[str] | None, state: dict) -> int:
    args = _parser().parse_args(argv)
    state["command"] = args.command
    try:
        check_files(args)
        from .._compilation_cache import enable_compilation_cache

        enable_compilation_cache()  # $PHONGFIT_CACHE_DIR, or the user's cache folder; off with PHONGFIT_CACHE_DIR=off
        return command(args.command).run(args)
    except (PhongfitError, OSError) as error:
        message = error.with_flag(FLAGS) if isinstance(error, ArgumentError) else error
        print(f"phongfit {args.command}: error: {message}", file=sys.stderr)
        return BAD_INPUT


def _interrupted(name: str, written: list[str]) -> str:
    done = f"wrote only {', '.join(written)}, each whole" if written else "nothing was written"
    return f"phongfit{' ' + name if name else ''}: interrupted; {done}"


def _exit_on_interrupt(state: dict) -> None:
    """From now on a Ctrl-C (SIGINT) ends the process at once, exit status 130, from a thread: the
    main thread may be inside a compiled computation or a callback from one, where an exception
    cannot unwind safely. Each output is then its old file or its new one, whole (renames are
    atomic), and the temporary file of a write in progress is removed."""
    wakeup, woken = os.pipe()
    os.set_blocking(woken, False)
    signal.set_wakeup_fd(woken)
    signal.signal(signal.SIGINT, lambda signum, frame: None)

    def wait() -> None:
        while os.read(wakeup, 1)[0] != signal.SIGINT:  # the wakeup fd receives each signal's number
            pass
        _writes.stop()
        try:
            sys.stdout.flush()
        finally:
            os.write(2, (_interrupted(state["command"], state["written"]) + "\n").encode())
            os._exit(INTERRUPTED)

    threading.Thread(target=wait, name="phongfit: Ctrl-C", daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    """`phongfit ARGV`: its exit status. With `argv` None (this process's own command line), a
    Ctrl-C at any moment ends the process at once with exit status 130 (docs/errors.md)."""
    state = {"command": "", "written": []}
    try:
        if argv is None:
            _exit_on_interrupt(state)
        with _writes.recorded() as state["written"]:
            return _run(argv, state)
    except KeyboardInterrupt:
        print(_interrupted(state["command"], state["written"]), file=sys.stderr)
        return INTERRUPTED
    finally:
        if argv is None:  # the work is done: what is left is the interpreter's exit
            signal.signal(signal.SIGINT, signal.SIG_IGN)
