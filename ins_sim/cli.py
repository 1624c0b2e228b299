"""``ins-sim`` command line.

Exit codes: 0 success, 2 bad input (arguments, spec or configuration files), 1 a failure
while running.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


class BadInput(Exception):
    """A user-supplied argument or file is invalid (exit code 2)."""


def _cmd_trajectories(args: argparse.Namespace) -> int:
    import trajectories as T

    if args.action == "list":
        rows = T.listing()
        if args.json:
            print(json.dumps([{"name": n, "description": d, "duration_s": s} for n, d, s in rows], indent=2))
        else:
            for n, d, s in rows:
                print(f"{n:22s} {s:8.1f} s  {d}")
        return EXIT_OK
    if not args.name:
        raise BadInput("trajectories show: give a trajectory name (see 'ins-sim trajectories list')")
    try:
        path = T.catalogue_path(args.name)
    except T.SpecError:
        p = Path(args.name)
        if not p.is_file():
            raise
        path = p
    spec = T.load_spec(path)
    if args.json:
        print(json.dumps({"name": spec.name, "description": spec.description, "duration_s": spec.duration_s,
                          "earth": spec.earth, "segments": [s.kind for s in spec.segments],
                          "overlays": [s.kind for s in spec.overlays]}, indent=2))
    else:
        print(path.read_text())
    return EXIT_OK


def _cmd_bench(args: argparse.Namespace) -> int:
    from . import bench

    if args.trajectory:
        plan = [(name, args.rate_hz, args.duration_s) for name in args.trajectory]
    elif args.quick:
        plan = list(bench.QUICK)
    else:
        import trajectories as T

        plan = [(name, args.rate_hz, args.duration_s) for name in T.names()]
    runs = [bench.run_ideal(n, r, d, coning=args.coning, progress=not (args.quiet or args.json)) for n, r, d in plan]
    if args.json:
        print(json.dumps([{"trajectory": r.trajectory, "rate_hz": r.rate_hz, "coning": r.coning,
                           "wall_s": r.wall_s, **r.summary} for r in runs], indent=2))
    else:
        print("Error-free IMU -> strapdown (free inertial from the true initial state):")
        print(bench.format_table(runs))
    return EXIT_OK


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v > 0.0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number > 0")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ins-sim", description="Strapdown INS simulator with dithered ring laser gyros.")
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("trajectories", help="list the shipped trajectories or show one")
    t.add_argument("action", nargs="?", choices=["list", "show"], default="list")
    t.add_argument("name", nargs="?", help="trajectory name (or a TOML path) for 'show'")
    t.add_argument("--json", action="store_true", help="machine-readable output")
    t.set_defaults(func=_cmd_trajectories)

    b = sub.add_parser("bench", help="navigate trajectories and print the navigation errors")
    b.add_argument("--quick", action="store_true", help="a short built-in selection (about a minute or less)")
    b.add_argument("--trajectory", action="append", help="catalogue trajectory to run (repeatable)")
    b.add_argument("--rate-hz", type=_positive_float, default=200.0, help="IMU rate (default 200)")
    b.add_argument("--duration-s", type=_positive_float, default=None, help="navigate only the first seconds")
    b.add_argument("--coning", choices=["none", "two-sample", "three-sample"], default="two-sample")
    b.add_argument("--json", action="store_true", help="machine-readable output")
    b.add_argument("--quiet", action="store_true", help="no progress bars")
    b.set_defaults(func=_cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    from trajectories import SpecError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (BadInput, SpecError) as exc:
        print(f"ins-sim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # a failure while running: say what failed, non-zero exit
        print(f"ins-sim: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
