"""``ins-sim`` command line.

Subcommands: ``trajectories``, ``scenarios``, ``simulate``, ``navigate``, ``calibrate``,
``bench``, ``montecarlo``, ``report``; ``--help`` on each. Exit codes: 0 success, 2 bad input
(arguments, scenario/spec/config files), 1 a failure while running (including a batch with
failed runs: the others are kept and reported).
"""

from __future__ import annotations

import argparse
import math
import sys
import textwrap
from pathlib import Path

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


class BadInput(Exception):
    """A user-supplied argument or file is invalid (exit code 2)."""


def _print_json(obj) -> None:
    from .output import dumps

    print(dumps(obj))


def _bar(total: int, desc: str, quiet: bool):
    if quiet:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="run", file=sys.stderr)


def _scenario(name: str, quick: bool = False, seed: int | None = None):
    from .scenario import load_scenario

    sc = load_scenario(name, quick=quick)
    return sc.with_seed(seed) if seed is not None else sc


# ------------------------------------------------------------------ trajectories / scenarios
def _cmd_trajectories(args: argparse.Namespace) -> int:
    import trajectories as T

    if args.action == "list":
        rows = T.listing()
        if args.json:
            _print_json([{"name": n, "description": d, "duration_s": s} for n, d, s in rows])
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
        _print_json(
            {
                "name": spec.name,
                "description": spec.description,
                "duration_s": spec.duration_s,
                "earth": spec.earth,
                "segments": [s.kind for s in spec.segments],
                "overlays": [s.kind for s in spec.overlays],
            }
        )
    else:
        print(path.read_text())
    return EXIT_OK


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from . import scenario as S

    if args.action == "list":
        rows = [S.load_scenario(n) for n in S.names()]
        if args.json:
            _print_json(
                [
                    {
                        "name": s.name,
                        "trajectory": s.trajectory,
                        "amplification": s.amplification,
                        "estimators": list(s.estimators),
                        "description": s.description,
                    }
                    for s in rows
                ]
            )
        else:
            for s in rows:
                print(
                    f"{s.name:28s} x{s.amplification:<5g} {s.calibration_duration_s:7.0f} s cal + "
                    f"{s.free_inertial_duration_s:5.0f} s free  {s.description[:70]}"
                )
        return EXIT_OK
    if not args.name:
        raise BadInput("scenarios show: give a scenario name (see 'ins-sim scenarios list')")
    _print_json(_scenario(args.name, args.quick).to_dict())
    return EXIT_OK


# ------------------------------------------------------------------ simulate / navigate / calibrate
def _cmd_simulate(args: argparse.Namespace) -> int:
    from .simulation import simulate_imu

    sc = _scenario(args.scenario, args.quick, args.seed)
    imu = simulate_imu(sc, progress=not (args.quiet or args.json))
    out = imu.save(args.out)
    info = {
        "file": str(out),
        "scenario": sc.name,
        "seed": sc.seed,
        "n_intervals": imu.n_intervals,
        "rate_hz": 1.0 / imu.dt,
        "duration_s": float(imu.t[-1] - imu.t[0]),
    }
    _print_json(info) if args.json else print(
        f"wrote {out}: {sc.name} seed {sc.seed}, {imu.n_intervals} intervals "
        f"at {1.0 / imu.dt:g} Hz ({info['duration_s']:g} s)"
    )
    return EXIT_OK


def _load_imu(path: str):
    from ins_sim.core.imu_data import ImuData

    p = Path(path)
    if not p.is_file():
        raise BadInput(f"IMU data file {path!r} not found")
    try:
        return ImuData.load(p)
    except (ValueError, KeyError, OSError) as exc:
        raise BadInput(f"{path}: not an ins-sim IMU data file ({exc})") from None


def _file_scenario(imu, path: str):
    from .scenario import scenario_from_record

    d = imu.metadata.get("scenario")
    if d is None:
        raise BadInput(f"{path}: the file records no scenario (written by 'ins-sim simulate'?)")
    return scenario_from_record(d, path)


def _window(imu, start: float | None, end: float | None):
    from .simulation import index_of

    k0 = index_of(imu, imu.t[0] if start is None else start)
    k1 = index_of(imu, imu.t[-1] if end is None else end)
    if k1 <= k0:
        raise BadInput(f"empty window [{start}, {end}] s")
    return imu.slice(k0, k1), k0, k1


def _cmd_navigate(args: argparse.Namespace) -> int:
    if args.trajectory:
        from . import bench

        r = bench.run_ideal(
            args.trajectory, args.rate_hz, args.duration_s, args.coning, progress=not (args.quiet or args.json)
        )
        res = {
            "trajectory": r.trajectory,
            "rate_hz": r.rate_hz,
            "coning": r.coning,
            "increments": "error-free",
            "wall_s": r.wall_s,
            **r.summary,
        }
    else:
        if not args.imu:
            raise BadInput("navigate: give an IMU data file (from 'ins-sim simulate') or --trajectory NAME")
        from ins_sim.core.earth import earth_from_name
        from ins_sim.strapdown.free_inertial import navigate_record

        from .runner import free_inertial_variants

        imu = _load_imu(args.imu)
        sc = _file_scenario(imu, args.imu)
        import trajectories as T

        spec = T.load_spec(T.catalogue_path(sc.trajectory))
        earth = earth_from_name(spec.earth, spec.gravity_m_per_s2)
        win, k1, k2 = _window(imu, args.start_s, args.end_s)
        variants = free_inertial_variants(imu, k1, k2, {})
        res = {
            "file": args.imu,
            "start_s": float(win.t[0]),
            "end_s": float(win.t[-1]),
            **{k: navigate_record(win, dth, dv, earth, args.coning).summary() for k, (dth, dv) in variants.items()},
        }
    if args.json:
        _print_json(res)
    else:
        for k, v in res.items():
            if isinstance(v, dict):
                print(
                    f"{k:10s} pos final {v['position_m_final']:.4g} m, max {v['position_m_max']:.4g} m; "
                    f"vel final {v['velocity_m_per_s_final']:.4g} m/s; att final {v['attitude_rad_final']:.4g} rad"
                )
            else:
                print(f"{k}: {v}")
    return EXIT_OK


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from . import estimation, simulation, statistics
    from .scenario import ESTIMATOR_NAMES

    imu = _load_imu(args.imu)
    sc = _file_scenario(imu, args.imu)
    traj = simulation.trajectory_of(sc)
    meas = simulation.simulate_aiding(sc, traj, traj.earth)
    cal, k0 = simulation.calibration_window(sc, imu)
    out, failed = {}, False
    priors = estimation.estimator_priors(sc)
    for name in args.estimator or list(sc.estimators):
        if name not in ESTIMATOR_NAMES:
            raise BadInput(f"calibrate: unknown estimator {name!r}; known: {', '.join(ESTIMATOR_NAMES)}")
        try:
            res = estimation.run_estimator(name, sc, cal, meas, simulation.true_state(imu, k0), traj.earth, priors)
            out[name] = {
                "status": "ok",
                **statistics.estimator_metrics(res),
                "observability": statistics.observability(res),
                "wall_s": res.wall_s,
            }
        except Exception as exc:
            out[name], failed = {"status": "failed", "message": f"{type(exc).__name__}: {exc}"}, True
    if args.json:
        _print_json(out)
    else:
        for name, e in out.items():
            print(f"{name}: {e['status']} {e.get('message', '')}")
            if e["status"] == "ok":
                for j, (kh, ks, kt) in enumerate(zip(e["K_hat"], e["K_sigma"], e["K_true"], strict=True)):
                    print(
                        f"  gyro {'xyz'[j]}: "
                        + "  ".join(f"{a:+.4e} ± {b:.1e} (true {c:+.4e})" for a, b, c in zip(kh, ks, kt, strict=True))
                    )
                obs = e["observability"]
                print(f"  regime: {obs['regime']} (gyro {obs['best_gyro']}: sigma/|K1| = {obs['sigma_over_K1']:.3g})")
    return EXIT_FAILURE if failed else EXIT_OK


# ------------------------------------------------------------------ bench / montecarlo / report
def _cmd_bench(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from . import bench
    from .report import TABLE_LEGEND, format_table, table_rows

    scenarios = bench.resolve(args.scenario, args.quick)
    if args.estimator:
        chosen = () if args.estimator == ["none"] else tuple(e for e in args.estimator if e != "none")
        scenarios = [replace(sc, estimators=chosen) for sc in scenarios]
    if args.sensor_mode:
        scenarios = [sc.with_sensor_mode(args.sensor_mode) for sc in scenarios]  # bad input now, not at run time
    bar = _bar(len(scenarios), "bench", args.quiet or args.json)

    def tick(r):
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{r.get('scenario', '')}: {r['status']}")

    try:
        res = bench.run_bench(scenarios, out_dir=args.out, jobs=args.jobs, on_done=tick)
    finally:
        if bar is not None:
            bar.close()
    ok = [r for r in res if r["status"] != "failed"]
    failed = [r for r in res if r["status"] == "failed"]
    if args.json:
        _print_json({"runs": res, "table": table_rows(ok)})
    else:
        print(format_table(table_rows(ok)))
        print(textwrap.fill(TABLE_LEGEND, 120))
        for r in ok:
            bad = {k: e.get("message") for k, e in r["metrics"]["estimators"].items() if e["status"] != "ok"}
            for k, m in bad.items():
                print(f"note: {r['scenario']}: {k} {m}", file=sys.stderr)
        for r in failed:
            print(f"FAILED {r['scenario']}: {r['message']}", file=sys.stderr)
        if args.out:
            print(f"results and report in {args.out}")
    return EXIT_FAILURE if failed else EXIT_OK


def _cmd_montecarlo(args: argparse.Namespace) -> int:
    from .montecarlo import aggregate, run_batch

    sc = _scenario(args.scenario, args.quick)
    seeds = list(range(args.first_seed, args.first_seed + args.runs))
    bar = _bar(len(seeds), f"montecarlo {sc.name}", args.quiet or args.json)
    res = run_batch(
        sc,
        seeds,
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        plots=not args.no_plots,
        on_done=(lambda r: bar.update(1)) if bar is not None else None,
    )
    if bar is not None:
        bar.close()
    agg = aggregate(args.out)
    out = {
        "batch_dir": str(res.batch_dir),
        "done": res.done,
        "skipped_finished": res.skipped,
        "failed": {str(k): v for k, v in res.failed.items()},
        "aggregate": agg,
    }
    if args.json:
        _print_json(out)
    else:
        print(
            f"{sc.name}: {len(res.done)} run(s) done, {len(res.skipped)} already finished, "
            f"{len(res.failed)} failed -> {res.batch_dir}"
        )
        for k, v in res.failed.items():
            print(f"  seed {k} FAILED: {v}", file=sys.stderr)
        for e in ("ekf", "smoother"):
            if e in agg:
                print(
                    f"  {e}: median K relative error {agg[e]['K_relative_error_median']}, "
                    f"fraction within 2 sigma {agg[e]['fraction_within_2sigma']:.2f}, n = {agg[e]['n']}"
                )
    return EXIT_FAILURE if res.failed else EXIT_OK


def _cmd_report(args: argparse.Namespace) -> int:
    from .report import write_report

    if not Path(args.results).is_dir():
        raise BadInput(f"report: {args.results!r} is not a results folder")
    try:
        out = write_report(args.results, args.out)
    except FileNotFoundError as exc:
        raise BadInput(str(exc)) from None
    _print_json({"report": str(out)}) if args.json else print(f"wrote {out}")
    return EXIT_OK


# ------------------------------------------------------------------ parser
def _number(kind: type[int] | type[float], low: float, low_open: bool = False):
    """An argparse type: ``kind`` (int or float) parsed from the text, finite, ``> low`` or ``>= low``."""
    noun = "an integer" if kind is int else "a number"
    rule = f"must be a finite number > {low:g}" if low_open else f"must be >= {low:g}"

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {noun}") from None
        if not (math.isfinite(v) and (v > low if low_open else v >= low)):
            raise argparse.ArgumentTypeError(f"{text!r}: {rule}")
        return v

    return parse


_positive_float = _number(float, 0.0, low_open=True)
_nonneg_int = _number(int, 0)
_positive_int = _number(int, 1)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ins-sim",
        description="Strapdown INS simulator with dithered ring laser gyros: "
        "scenarios, dynamic-error calibration (EKF, gtsam smoother) and benchmarks.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("trajectories", help="list the shipped trajectories or show one")
    t.add_argument("action", nargs="?", choices=["list", "show"], default="list")
    t.add_argument("name", nargs="?", help="trajectory name (or a TOML path) for 'show'")
    _common(t)
    t.set_defaults(func=_cmd_trajectories)

    s = sub.add_parser("scenarios", help="list the shipped scenarios (and their -amplified variants) or show one")
    s.add_argument("action", nargs="?", choices=["list", "show"], default="list")
    s.add_argument("name", nargs="?", help="scenario name or TOML path for 'show'")
    s.add_argument("--quick", action="store_true", help="show the shortened [quick] form")
    _common(s)
    s.set_defaults(func=_cmd_scenarios)

    m = sub.add_parser("simulate", help="scenario -> IMU data file (.npz: increments + truth)")
    m.add_argument("scenario", help="scenario name (see 'ins-sim scenarios') or TOML path")
    m.add_argument("--out", "-o", required=True, help="output .npz file")
    m.add_argument("--seed", type=_nonneg_int, help="override the scenario's seed")
    m.add_argument("--quick", action="store_true", help="the scenario's shortened [quick] form")
    _common(m)
    m.set_defaults(func=_cmd_simulate)

    n = sub.add_parser(
        "navigate",
        help="free-inertial navigation of an IMU data file (or error-free increments of a "
        "trajectory) and its errors against truth",
    )
    n.add_argument("imu", nargs="?", help="IMU data file from 'ins-sim simulate'")
    n.add_argument("--start-s", type=float, help="start of the window (default: start of the record)")
    n.add_argument("--end-s", type=float, help="end of the window (default: end of the record)")
    n.add_argument("--trajectory", help="navigate error-free increments of this catalogue trajectory instead")
    n.add_argument("--rate-hz", type=_positive_float, default=200.0, help="IMU rate for --trajectory (default 200)")
    n.add_argument("--duration-s", type=_positive_float, default=None, help="--trajectory: only the first seconds")
    n.add_argument("--coning", choices=["none", "two-sample", "three-sample"], default="two-sample")
    _common(n)
    n.set_defaults(func=_cmd_navigate)

    c = sub.add_parser("calibrate", help="estimate K (EKF and/or smoother) on the calibration window of an IMU file")
    c.add_argument("imu", help="IMU data file from 'ins-sim simulate' (its scenario gives the aiding plan)")
    c.add_argument(
        "--estimator",
        action="append",
        choices=["ekf", "smoother"],
        help="estimator to run (repeatable; default: the scenario's)",
    )
    _common(c)
    c.set_defaults(func=_cmd_calibrate)

    b = sub.add_parser("bench", help="run scenarios end to end; print the raw vs compensated comparison table")
    b.add_argument(
        "scenario", nargs="*", help="scenario names (default: the whole catalogue and its -amplified variants)"
    )
    b.add_argument("--quick", action="store_true", help="a short built-in selection, shortened (about a minute)")
    b.add_argument("--out", "-o", help="write every run (summary.json, timeseries.npz, plots) and report.md here")
    b.add_argument("--jobs", "-j", type=_positive_int, default=1, help="scenarios run in parallel processes")
    b.add_argument(
        "--estimator",
        action="append",
        choices=["ekf", "smoother", "none"],
        help="override the scenarios' estimators (repeatable; 'none': raw vs true-K only)",
    )
    b.add_argument(
        "--sensor-mode",
        choices=["model", "physics"],
        help="override the scenarios' sensor mode (physics: dithered flexure and pulse counting at "
        "the counter rate, much slower)",
    )
    _common(b)
    b.set_defaults(func=_cmd_bench)

    mc = sub.add_parser("montecarlo", help="a scenario over many seeds; resumable; local pool or Dask cluster")
    mc.add_argument("scenario", help="scenario name or TOML path")
    mc.add_argument("--runs", "-n", type=_positive_int, default=10, help="number of seeds (default 10)")
    mc.add_argument("--first-seed", type=_nonneg_int, default=0, help="seeds are first-seed .. first-seed+runs-1")
    mc.add_argument("--out", "-o", required=True, help="batch folder (rerun the same command to resume)")
    mc.add_argument(
        "--workers",
        "-w",
        type=_nonneg_int,
        default=None,
        help="local processes (default: CPU count; 0 = in this process)",
    )
    mc.add_argument("--scheduler", help="Dask distributed scheduler address, e.g. tcp://host:8786")
    mc.add_argument("--quick", action="store_true", help="the scenario's shortened [quick] form")
    mc.add_argument("--no-plots", action="store_true", help="skip the per-run PNG plots")
    _common(mc)
    mc.set_defaults(func=_cmd_montecarlo)

    r = sub.add_parser("report", help="Markdown report (table + a section per run, plots linked) of a results folder")
    r.add_argument("results", help="folder written by 'bench --out' or 'montecarlo --out'")
    r.add_argument("--out", "-o", help="report file (default: RESULTS/report.md)")
    _common(r)
    r.set_defaults(func=_cmd_report)
    return p


def main(argv: list[str] | None = None) -> int:
    from trajectories import SpecError

    from .scenario import ScenarioError

    args = build_parser().parse_args(argv)
    if getattr(args, "scheduler", None) and not args.scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://")):
        print(
            f"ins-sim: error: --scheduler {args.scheduler!r}: expected an address such as tcp://host:8786",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    try:
        return args.func(args)
    except (BadInput, SpecError, ScenarioError) as exc:
        print(f"ins-sim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("ins-sim: interrupted (finished runs are kept; rerun to resume)", file=sys.stderr)
        return EXIT_FAILURE
    except Exception as exc:  # a failure while running: say what failed, non-zero exit
        print(f"ins-sim: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
