"""The ``bayes-ves`` command: a thin layer over the library."""

from __future__ import annotations

import argparse
import sys

from . import __version__

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="bayes-ves",
        description="Bayesian inference of membrane pre-stress T0 and area compressibility "
        "modulus K_A from AFM indentation of giant vesicles (tension-based membrane model).",
    )
    p.add_argument("--version", action="version", version=f"bayes-ves {__version__}")
    p.add_subparsers(dest="command", metavar="COMMAND")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
