"""The command line: ``python -m dp_lab <command> --help``.

Commands:
    quickstart   run the course's main job end to end and write its outputs
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def cmd_quickstart(args: argparse.Namespace) -> int:
    from .quickstart import run_toy
    out = run_toy(Path(args.out), fast=args.fast)
    print(f"figure: {out['figure']}")
    print(f"diffusion samples  left {out['diffusion']['left']:.0%}  right {out['diffusion']['right']:.0%}  "
          f"through the obstacle {out['diffusion']['gap']:.0%}")
    print(f"MSE regressor      through the obstacle {out['regressor']['gap']:.0%}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .runtime import is_fast
    p = argparse.ArgumentParser(prog="python -m dp_lab", description="Diffusion Policy course tools.")
    sub = p.add_subparsers(dest="command", required=True)
    q = sub.add_parser("quickstart", help="run the course end to end (for now: the 2D multimodal toy)",
                       description="Train the 2D multimodal toy (diffusion vs MSE regression) and write its figure.")
    q.add_argument("--out", default="outputs/quickstart", help="output folder (default: %(default)s)")
    q.add_argument("--fast", action="store_true", default=is_fast(),
                   help="shrink training, as DP_LAB_FAST=1 does (default: %(default)s)")
    q.set_defaults(func=cmd_quickstart)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
