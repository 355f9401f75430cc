"""The ``mvtrack`` command line: one subcommand per module ``mvtrack/cmd_<name>.py``.

Each command module exposes ``add_parser(subparsers)`` (returning its parser) and
``run(args) -> int``. User mistakes (the project's ``MvtrackError``) print one line and exit 2;
``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from mvtrack.checks import MvtrackError

# Registered command modules, in --help order.
COMMANDS: tuple[str, ...] = (
    "synth",
    "recon",
    "track",
    "eval",
    "run",
    "demo",
    "config",
    "import",
    "export",
    "view",
)

EPILOG = """examples:
  mvtrack demo                          synthesise the built-in scene and run everything
  mvtrack synth dancer scenes/dancer    write a synthetic scene directory
  mvtrack run scenes/dancer runs/dancer recon -> track -> eval in one go
  mvtrack view runs/dancer              cameras, videos, hulls and the coloured mesh in Rerun
  mvtrack export runs/dancer            USD (mesh + cameras + colours) for Blender/Houdini/Maya
  mvtrack <command> --help              options of one command
"""


def _available_commands() -> list:
    mods = []
    for name in COMMANDS:
        try:
            mods.append(importlib.import_module(f"mvtrack.cmd_{name}"))
        except ModuleNotFoundError as exc:
            if exc.name != f"mvtrack.cmd_{name}":
                raise
    return mods


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mvtrack",
        description="Multi-view 4D capture: videos -> silhouettes -> visual hulls -> "
        "one fixed-topology tracked mesh -> silhouette reprojection error.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from mvtrack import __version__

    parser.add_argument("--version", action="version", version=f"mvtrack {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bars, errors only")
    common.add_argument("-v", "--verbose", action="store_true", help="log details")
    common.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _available_commands():
        mod.add_parser(sub, parents=[common])
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    level = logging.WARNING if args.quiet else (logging.DEBUG if args.verbose else logging.INFO)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    from mvtrack.progress import set_quiet

    set_quiet(args.quiet)
    try:
        return int(args.func(args) or 0)
    except (MvtrackError, FileExistsError) as exc:
        if args.debug:
            raise
        print(f"mvtrack {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
