"""``mvtrack config``: show presets and check config files."""

from __future__ import annotations

import argparse
import json

from mvtrack.config import PRESETS, load_config, preset_text

EXAMPLES = """examples:
  mvtrack config show default            the default preset as TOML (a starting point to edit)
  mvtrack config show fast --resolved    every option of a preset, defaults filled in (JSON)
  mvtrack config check my.toml           validate a config file against its preset
"""


def add_parser(sub, parents):
    p = sub.add_parser("config", parents=parents, help="show presets, check config files",
                       description="Show the shipped presets or validate a config file.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    action = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = action.add_parser("show", help="print a preset")
    show.add_argument("preset", choices=PRESETS)
    show.add_argument("--resolved", action="store_true", help="all options as JSON, defaults included")
    check = action.add_parser("check", help="validate a config file")
    check.add_argument("file")
    check.add_argument("--preset", choices=PRESETS, default="default")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    if args.action == "show":
        if args.resolved:
            print(json.dumps(load_config(preset=args.preset).to_dict(), indent=2))
        else:
            print(preset_text(args.preset), end="")
        return 0
    cfg = load_config(args.file, preset=args.preset)
    print(json.dumps(cfg.to_dict(), indent=2))
    print(f"{args.file}: valid", flush=True)
    return 0
