"""The ``hyriso`` command line: ``describe``, ``run``, ``reproduce`` (more in later versions).

Every sub-command validates its inputs before any compute starts and calls the same library
functions that the experiments and tests call.
"""

from __future__ import annotations

import argparse
import sys


def _enable_x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def _cmd_describe(args) -> int:
    from .config import load_robot
    from .robot import describe

    print(describe(load_robot(args.robot)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hyriso", description="Hybrid rigid-soft robot simulation and control")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("describe", help="print a robot's model summary (links, variables, Θ₂)")
    d.add_argument("robot", nargs="?", default="paper_2R2S", help="a built-in name or a robot TOML file")
    d.set_defaults(func=_cmd_describe)
    return p


def main(argv: list[str] | None = None) -> int:
    from .config import ConfigError
    from .robot import RobotError

    args = build_parser().parse_args(argv)
    _enable_x64()
    try:
        return args.func(args)
    except (ConfigError, RobotError) as exc:
        print(f"hyriso: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
