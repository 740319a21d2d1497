"""The ``fovmpc`` command: the table of sub-commands and the entry point.

One module per command (``fovmpc.cli.<command>``): it parses the
arguments and calls the library; this file only declares the table. A module listed here provides
``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from types import ModuleType

from ..lazy import MissingExtra

__all__ = ["COMMANDS", "CliError", "build_parser", "command_module", "main"]

#: sub-command → (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("fovmpc.cli.simulate", "the Sec. IV simulation on the linear model (Fig. 3)"),
    "run": ("fovmpc.cli.run", "run one scenario file"),
    "repro": ("fovmpc.cli.repro", "reproduce the paper: every run, figures, summary.json, report.md"),
    "sweep": ("fovmpc.cli.sweep", "many runs per cell over a grid of overrides, on Dask, with confidence intervals"),
    "bench": ("fovmpc.cli.bench", "benchmark the solver against OSQP, DAQP and cvxpy + Clarabel"),
    "node": ("fovmpc.cli.node", "run a controller or simulator node over LCM (or the simulator behind MAVLink)"),
    "hil": ("fovmpc.cli.hil", "controller and RotorPy simulator as separate processes over LCM"),
    "fly": ("fovmpc.cli.fly", "fly a scenario's controller on a PX4 or ArduPilot vehicle over MAVLink"),
    "replay": ("fovmpc.cli.replay", "re-run the controller on a recorded LCM log"),
    "animate": ("fovmpc.cli.animate", "animate a run log or a hil log (GIF, MP4)"),
    "export": ("fovmpc.cli.export", "export a run log or a hil log as MCAP for Foxglove"),
    "detect": ("fovmpc.cli.detect", "fiducial fixes from a video or a folder of images (detections.csv)"),
    "vision-map": ("fovmpc.cli.vision_map", "detection rate and error over the camera's pyramid, rendered"),
}


def command_module(name: str) -> ModuleType:
    """The module of the sub-command ``name`` (a key of :data:`COMMANDS`), imported now.

    Each import is written out instead of ``importlib.import_module(COMMANDS[name][0])``: import-linter
    (grimp) reads import statements, including those inside functions, but not module names in strings, so
    this way it sees every command's imports and checks them against the layers. Being inside a function,
    an import runs only for the command that is selected, so ``import fovmpc.cli`` and ``fovmpc --help``
    stay as light as with ``importlib`` (a static import at module level would load every command's
    dependencies at start-up; one under ``if TYPE_CHECKING:`` or in a module nobody imports would show the
    linter imports the program does not make). ``tests/cli/test_commands.py`` checks that this function
    and :data:`COMMANDS` agree.

    Raises
    ------
    KeyError
        ``name`` is not a command.
    ImportError
        The command needs an optional part that is not installed.
    """
    match name:
        case "simulate":
            from . import simulate as mod
        case "run":
            from . import run as mod
        case "repro":
            from . import repro as mod
        case "sweep":
            from . import sweep as mod
        case "bench":
            from . import bench as mod
        case "node":
            from . import node as mod
        case "hil":
            from . import hil as mod
        case "replay":
            from . import replay as mod
        case "animate":
            from . import animate as mod
        case "export":
            from . import export as mod
        case "detect":
            from . import detect as mod
        case "vision-map":
            from . import vision_map as mod
        case "fly":
            from . import fly as mod
        case _:
            raise KeyError(f"no such command: {name!r}")
    return mod


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; only ``selected``'s module is imported (keeps start-up fast and lets an
    optional part that is not installed fail only its own command)."""
    parser = argparse.ArgumentParser(
        prog="fovmpc", description="Barrier MPC that keeps a quadrotor inside a ground robot's camera field of view."
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"fovmpc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (_module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name != selected:
            continue
        try:
            mod = command_module(name)
            add = mod.add_arguments
        except MissingExtra as exc:
            p.set_defaults(_missing=str(exc))
            p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
            continue
        except (ImportError, AttributeError) as exc:
            p.set_defaults(_missing=f"unavailable ({type(exc).__name__}: {exc})")
            p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
            continue
        add(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fovmpc`` command; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    selected = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(selected if selected in COMMANDS else None)
    args = parser.parse_args(argv)
    missing = getattr(args, "_missing", None)
    if missing is not None:
        print(f"fovmpc {args.command}: {missing}", file=sys.stderr)
        return 2
    mod = command_module(args.command)
    try:
        return int(mod.run(args) or 0)
    except MissingExtra as exc:  # an optional dependency: one line naming the extra to install
        text = str(exc)
        print(text if text.startswith(f"fovmpc {args.command} ") else f"fovmpc {args.command}: {text}",
              file=sys.stderr)
        return 2
    except (CliError, ValueError, FileNotFoundError) as exc:
        print(f"fovmpc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fovmpc {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
