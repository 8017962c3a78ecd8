"""The ``torch-payload`` command line: thin over the library.

    torch-payload demo                          # the main job end to end, small defaults
    torch-payload simulate --dataset cartesian --trajectories 100 --seed 0 \\
        --payload box:mass=1.2,size=0.1x0.1x0.1 --noise realistic --out data/c.parquet
    torch-payload identify --data data/payload.parquet --calibration data/gripper.parquet
    torch-payload identify-online --data data/payload.parquet --calibration data/gripper.parquet
    torch-payload report --data data/payload.parquet --calibration data/gripper.parquet \\
        --out report.html
    torch-payload tare --data data/g.parquet --calibration data/gripper.parquet --out g0.parquet
    torch-payload import --format rtde --input log.csv --robot urdf/ur5e.urdf \\
        --torque-constants k1,...,k6 --out data/p.parquet
    torch-payload fit --config configs/effort_cartesian.yaml     # LightningCLI
    torch-payload test --config configs/serial_cartesian.yaml --ckpt_path ...
    torch-payload export --effort-ckpt E.ckpt --wrench-ckpt W.ckpt --out predictor.pt \\
        [--rank 64|full]

Exit status: 0 done; 2 refused (a bad argument or input, one line ``torch-payload
COMMAND: error: ...`` naming it, checked before any work where it can be); 1 an unexpected
error (a bug: one line, the traceback with ``--debug`` or ``TORCH_PAYLOAD_DEBUG=1``); 130
interrupted (Ctrl-C); 143 terminated (SIGTERM; cleaned up as after Ctrl-C); 141 the reader of
the output went away (``| head``), quietly.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from torch_payload.cli import demo, export, identify, importing, live, online, replay, simulate
from torch_payload.cli._args import CommandError

__all__ = ["build_parser", "main"]

LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")

#: Each command module adds its sub-commands (heavy imports happen in their run functions).
SUBCOMMANDS: tuple[Callable[[Any], None], ...] = (
    demo.add_parser, simulate.add_parser, identify.add_parsers, live.add_parser,
    importing.add_import_parser, online.add_parsers, export.add_parser, replay.add_parser)


def _run_lightning(argv: Sequence[str], debug: bool) -> int:
    """``fit``/``validate``/``test``/``predict``: LightningCLI, under the same promise (its
    refusals and argument errors are one line with status 2, printed by ``run_cli``)."""
    command = f"torch-payload {argv[0]}"
    if "--debug" in argv:  # ours, not LightningCLI's
        argv = [a for a in argv if a != "--debug"]
        debug = True
    try:
        from torch_payload.lightning.cli import run_cli

        run_cli(list(argv), exit_on_refusal=True, debug=debug)
        sys.stdout.flush()
    except SystemExit as exit_:
        return exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 2)
    except BrokenPipeError:
        _quiet_stdout()
        return 141
    except KeyboardInterrupt:
        return 130
    except Exception as err:
        return _internal_error(command, err, debug)
    return 0


def _internal_error(command: str, err: Exception, debug: bool) -> int:
    """An unexpected exception: one line naming the bug report (the traceback with
    ``--debug``), exit status 1."""
    if debug:
        traceback.print_exc()
    print(f"{command}: internal error ({type(err).__name__}: {_message(err)}); this is a "
          f"bug: please report it with the traceback that --debug (or {DEBUG_ENV}=1) "
          "shows", file=sys.stderr)
    return 1


#: The refusals: a bad argument or input, exit status 2 with one line. The package's
#: DatasetError, IdentificationError and CheckpointError are ValueErrors; OSErrors are the
#: file system's answers (missing, permission, full disk).
REFUSALS: tuple[type[BaseException], ...] = (CommandError, ValueError, OSError)

DEBUG_ENV = "TORCH_PAYLOAD_DEBUG"


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line ``PROG: error: ...``, exit status 2
    (not the usage block)."""

    def _print_message(self, message: str, file: Any = None) -> None:
        # argparse swallows OSError here; a closed pipe must reach main's BrokenPipeError
        if message:
            (file or sys.stderr).write(message)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="torch-payload", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true",
                        help=f"show the traceback of an error (or set {DEBUG_ENV}=1)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    for p in list(sub.choices.values()):
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help=f"show the traceback of an error (or set {DEBUG_ENV}=1)")
    for name in LIGHTNING_COMMANDS:
        sub.add_parser(name, help=f"LightningCLI {name} (see torch-payload {name} --help)",
                       add_help=False)
    return parser


def _command_parser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            found: argparse.ArgumentParser = action.choices[command]
            return found
    return parser


def _message(err: BaseException) -> str:
    """One line for a refusal."""
    if isinstance(err, OSError) and not isinstance(err, CommandError) and err.filename:
        text = f"{err.filename}: {err.strerror or err}"
    else:
        text = str(err) or type(err).__name__
    return " ".join(text.split())


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at devnull so that the interpreter's final flush
    raises nothing (Python's documented recipe, ``signal`` module notes)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # no real descriptor (captured in tests)
        pass


class Terminated(BaseException):
    """SIGTERM, raised where the process is (a ``BaseException``, as ``KeyboardInterrupt``
    is, so that every ``finally`` and temporary-file clean-up runs)."""


def _terminate(signum: int, frame: Any) -> None:
    raise Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """The ``torch-payload`` entry point; returns the exit status (see the module text).

    SIGTERM stops a command as Ctrl-C does (nothing half-written), with exit status 143.
    """
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return _main(argv)
    except Terminated:
        return 143
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = os.environ.get(DEBUG_ENV, "").strip() not in ("", "0")
    lead = 1 if argv[:1] == ["--debug"] else 0
    if len(argv) > lead and argv[lead] in LIGHTNING_COMMANDS:
        return _run_lightning(argv[lead:], debug or bool(lead))
    command = "torch-payload"
    args: argparse.Namespace | None = None
    try:
        try:
            parser = build_parser()
            args, extra = parser.parse_known_args(argv)
            if extra:  # named by the command's parser: `torch-payload COMMAND: error: ...`
                _command_parser(parser, args.command).error(
                    f"unrecognized arguments: {' '.join(extra)}")
        except SystemExit as exit_:  # --help (0) or a one-line argument error (2)
            sys.stdout.flush()  # --help into a closed pipe: a broken pipe, below
            return exit_.code if isinstance(exit_.code, int) else 2
        debug = debug or bool(getattr(args, "debug", False))
        command = f"torch-payload {args.command}"
        result: int = args.func(args)
        sys.stdout.flush()  # a broken pipe shows here, not in the interpreter's exit
    except BrokenPipeError:
        _quiet_stdout()
        return 141
    except (KeyboardInterrupt, Terminated) as stop:
        hint = getattr(args, "interrupt_hint", None)
        if hint:
            print(f"{command}: interrupted; {hint}", file=sys.stderr)
        return 143 if isinstance(stop, Terminated) else 130
    except REFUSALS as err:
        if debug:
            traceback.print_exc()
        print(f"{command}: error: {_message(err)}", file=sys.stderr)
        return 2
    except Exception as err:
        return _internal_error(command, err, debug)
    return result


if __name__ == "__main__":
    sys.exit(main())
