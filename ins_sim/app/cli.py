"""``ins-sim`` command line.

Subcommands: ``trajectories``, ``scenarios``, ``simulate``, ``navigate``, ``calibrate``,
``export``, ``bench``, ``montecarlo``, ``report``, ``study``, ``map``; ``--help`` on each. Exit
codes: 0 success, 2 bad input (arguments, scenario/spec/config files, IMU files of every
format, an output path that cannot be written, found before any work starts; a batch folder of
another batch; a scheduler that is not reachable or not Dask), 1 a failure while running
(including a batch with failed runs: the others are kept and reported) or an interruption
(SIGINT or SIGTERM: temporary files removed, finished runs kept).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import textwrap
import threading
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


# ------------------------------------------------------------------ simulate / navigate / calibrate / export
def _out_file(path: str, flag: str = "--out") -> Path:
    """``path`` as an output file, checked before any work starts: its folder exists and takes a
    new file (a probe file is created and removed: permissions, read-only file systems), and
    ``path`` is not a folder. The message names the flag and the path given."""
    p = Path(path)
    folder = p.parent
    if p.is_dir():
        raise BadInput(f"{flag} {path!r}: is a folder, expected a file name")
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise BadInput(f"{flag} {path!r}: the folder {str(folder)!r} {what}")
    _probe_writable(folder, flag, path)
    return p


def _out_folder(path: str, flag: str = "--out") -> Path:
    """``path`` as an output folder, checked before any work starts (not created here): an
    existing folder, or a new one whose nearest existing parent folder takes new entries."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise BadInput(f"{flag} {path!r}: exists and is not a folder")
    base = p
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise BadInput(f"{flag} {path!r}: {str(base)!r} is not a folder")
    _probe_writable(base, flag, path)
    return p


def _probe_writable(folder: Path, flag: str, path: str) -> None:
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".ins-sim-probe.", suffix=".tmp")
    except OSError as exc:
        raise BadInput(f"{flag} {path!r}: cannot write in {str(folder)!r} ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .simulation import simulate_imu

    out_path = _out_file(args.out)
    sc = _scenario(args.scenario, args.quick, args.seed)
    imu = simulate_imu(sc, progress=not (args.quiet or args.json))
    out = imu.save(out_path)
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


def _load_imu(path: str, fmt: str | None = None):
    """The IMU record at ``path`` in format ``fmt`` (default ``ins-sim``: the documented .npz)."""
    from ins_sim.core.imu_data import ImuDataError

    from .formats import FormatError, read_imu

    if not Path(path).exists():
        raise BadInput(f"IMU data file {path!r} not found")
    try:
        return read_imu(path, fmt or "ins-sim")
    except (ImuDataError, FormatError) as exc:
        raise BadInput(str(exc)) from None


def _file_scenario(imu, path: str):
    from .scenario import scenario_from_record

    d = imu.metadata.get("scenario")
    if d is None:
        raise BadInput(
            f"{path}: the file records no scenario (it was not written by 'ins-sim simulate'): give "
            "--scenario NAME_OR_FILE for the aiding plan and the calibration window"
        )
    return scenario_from_record(d, path)


def _window(imu, start: float | None, end: float | None):
    from .simulation import index_of

    k0 = index_of(imu, imu.t[0] if start is None else start)
    k1 = index_of(imu, imu.t[-1] if end is None else end)
    if k1 <= k0:
        raise BadInput(f"empty window [{start}, {end}] s")
    return imu.slice(k0, k1), k0, k1


def _trajectory_arg(text: str) -> str:
    """``--trajectory``: a catalogue name or a motion spec file (``*.toml``) that exists."""
    import trajectories as T

    if text.endswith(".toml"):
        if not Path(text).is_file():
            raise BadInput(f"--trajectory {text!r}: motion spec file not found")
        T.load_spec(text)  # a SpecError names the file and the field
        return str(Path(text).resolve())
    T.catalogue_path(text)
    return text


def _earth(imu, args: argparse.Namespace):
    """The Earth of a record: its scenario's trajectory (``--scenario``, else the file's), else
    WGS-84 with a note on stderr."""
    import trajectories as T
    from ins_sim.core.earth import earth_from_name

    if args.scenario:
        sc = _scenario(args.scenario)
    elif imu.metadata.get("scenario") is not None:
        sc = _file_scenario(imu, args.imu)
    else:
        print(
            f"note: {args.imu} records no scenario: the WGS-84 Earth is assumed (--scenario gives a scenario's)",
            file=sys.stderr,
        )
        return earth_from_name("wgs84"), "wgs84"
    spec = T.load_spec(sc.trajectory_path)
    return earth_from_name(spec.earth, spec.gravity_m_per_s2), spec.earth


def _cmd_navigate(args: argparse.Namespace) -> int:
    if args.trajectory and args.imu:
        raise BadInput(f"navigate: give an IMU data file ({args.imu!r}) or --trajectory {args.trajectory!r}, not both")
    if args.trajectory:
        for flag, v in (("--start-s", args.start_s), ("--end-s", args.end_s), ("--scenario", args.scenario),
                        ("--initial", args.initial), ("--format", args.format)):  # fmt: skip
            if v is not None:
                raise BadInput(f"navigate --trajectory: {flag} applies to an IMU data file, not to a trajectory")
        from . import bench

        rate = 200.0 if args.rate_hz is None else args.rate_hz
        r = bench.run_ideal(
            _trajectory_arg(args.trajectory), rate, args.duration_s, args.coning, progress=not (args.quiet or args.json)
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
            raise BadInput("navigate: give an IMU data file (from 'ins-sim simulate') or --trajectory NAME_OR_FILE")
        for flag, v in (("--rate-hz", args.rate_hz), ("--duration-s", args.duration_s)):
            if v is not None:
                raise BadInput(f"navigate {args.imu}: {flag} applies to --trajectory (an IMU file has its own rate)")
        imu = _load_imu(args.imu, args.format)
        earth, earth_name = _earth(imu, args)
        win, k1, k2 = _window(imu, args.start_s, args.end_s)
        res = {"file": args.imu, "start_s": float(win.t[0]), "end_s": float(win.t[-1]), "earth": earth_name}
        res.update(_navigate_file(imu, win, k1, k2, earth, args))
    if args.json:
        _print_json(res)
    else:
        for k, v in res.items():
            if isinstance(v, dict) and "position_m_final" in v:
                print(
                    f"{k:10s} pos final {v['position_m_final']:.4g} m, max {v['position_m_max']:.4g} m; "
                    f"vel final {v['velocity_m_per_s_final']:.4g} m/s; att final {v['attitude_rad_final']:.4g} rad"
                )
            else:
                print(f"{k}: {v}")
    return EXIT_OK


def _navigate_file(imu, win, k1: int, k2: int, earth, args: argparse.Namespace) -> dict:
    """A record with truth: the errors of every variant (:func:`runner.free_inertial_variants`)
    against it; without truth: the final state from ``--initial``."""
    import numpy as np

    from ins_sim.core.nav_state import NavState
    from ins_sim.core.rotations import dcm_to_euler, euler_to_dcm
    from ins_sim.strapdown.free_inertial import navigate_record
    from ins_sim.strapdown.mechanization import Strapdown

    from .runner import free_inertial_variants

    if imu.has_truth:
        if args.initial is not None:
            raise BadInput(f"navigate {args.imu}: the file has truth, navigation starts from it (leave out --initial)")
        variants = free_inertial_variants(imu, k1, k2, {})
        finite = {k: v for k, v in variants.items() if np.isfinite(v[0]).all() and np.isfinite(v[1]).all()}
        return {k: navigate_record(win, dth, dv, earth, args.coning).summary() for k, (dth, dv) in finite.items()}
    if args.initial is None:
        raise BadInput(
            f"navigate {args.imu}: the file records no truth, so navigation needs an initial state: --initial "
            "LAT_DEG LON_DEG HEIGHT_M V_N V_E V_D ROLL_DEG PITCH_DEG YAW_DEG (or a file with truth, to start "
            "from it and score against it)"
        )
    x = np.asarray(args.initial, dtype=float)
    flat = earth.__class__.__name__ == "FlatEarth"
    pos = x[:3] if flat else np.array([np.deg2rad(x[0]), np.deg2rad(x[1]), x[2]])
    try:
        sd = Strapdown(NavState(win.t[0], pos, x[3:6], euler_to_dcm(np.deg2rad(x[6:9]))), win.dt, earth, args.coning)
    except ValueError as exc:
        raise BadInput(f"navigate --initial: {exc}") from None
    sol = sd.run(win.dtheta_b, win.dv_b)
    end = sd.state
    p = end.pos if flat else [float(np.rad2deg(end.pos[0])), float(np.rad2deg(end.pos[1])), float(end.pos[2])]
    return {
        "truth": False,
        "n_updates": len(sol),
        "final": {
            "t_s": float(end.t),
            ("pos_ned_m" if flat else "lat_lon_deg_height_m"): list(map(float, p)),
            "v_n_m_per_s": end.v_n.tolist(),
            "roll_pitch_yaw_deg": np.rad2deg(dcm_to_euler(end.C_nb)).tolist(),
        },
    }


def _calibration_scenario(imu, args: argparse.Namespace):
    """The scenario that gives the aiding plan and the windows (``--scenario``, else the file's),
    at the file's rate; its windows inside the record, its trajectory that of the file's truth."""
    from dataclasses import replace

    import numpy as np

    from . import simulation

    if args.quick and not args.scenario:
        raise BadInput("calibrate: --quick applies to --scenario (a file's recorded scenario is used as recorded)")
    sc = _scenario(args.scenario, args.quick) if args.scenario else _file_scenario(imu, args.imu)
    rate = 1.0 / imu.dt
    if abs(rate - sc.nav_rate_hz) > 1e-9 * rate:
        sc = replace(sc, nav_rate_hz=rate)  # the record's own rate
    lo, hi = sc.calibration_start_s, sc.calibration_end_s
    if lo < imu.t[0] - 1e-9 or hi > imu.t[-1] + 1e-9:
        raise BadInput(
            f"calibrate {args.imu}: the calibration window [{lo:g}, {hi:g}] s of scenario {sc.name!r} is outside "
            f"the record [{imu.t[0]:g}, {imu.t[-1]:g}] s (a shorter window: --quick or a scenario file)"
        )
    traj = simulation.trajectory_of(sc)
    if imu.has_truth:  # the truth at 11 points of the window against the scenario's motion
        k = np.unique(np.linspace(simulation.index_of(imu, lo), simulation.index_of(imu, hi), 11).round().astype(int))
        tr = traj.evaluate(imu.t[k], 1)
        d_pos = np.abs(np.asarray(tr.pos) - imu.pos[k]).max(axis=0)
        d_att = np.abs(np.asarray(tr.C_nb) - imu.C_nb[k]).max()
        if np.any(d_pos > [1e-6, 1e-6, 1.0]) or d_att > 1e-4:
            raise BadInput(
                f"calibrate {args.imu}: the file's truth over [{lo:g}, {hi:g}] s does not follow trajectory "
                f"{sc.trajectory!r} of scenario {sc.name!r} (its aiding would describe another motion): position "
                f"differs by up to {d_pos.tolist()} (rad, rad, m), attitude by {d_att:.3g}"
            )
    return sc, traj


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    import numpy as np

    from . import estimation, simulation, statistics
    from .scenario import ESTIMATOR_NAMES

    imu = _load_imu(args.imu, args.format)
    sc, traj = _calibration_scenario(imu, args)
    if "dynamic_error_model" not in imu.metadata:  # an imported record: the scenario's sensors say
        kind = sc.sensor_config().gyros[0].dynamic_error_model
        imu = replace(imu, metadata={**imu.metadata, "dynamic_error_model": kind})
    meas = simulation.simulate_aiding(sc, traj, traj.earth)
    cal, _ = simulation.calibration_window(sc, imu)
    if not imu.has_truth:  # the scenario's motion is the reference: the initial state, the NEES
        tr = traj.evaluate(cal.t, 1)
        cal = replace(cal, pos=tr.pos, v_n=tr.v_n, C_nb=tr.C_nb)
    initial = simulation.true_state(cal, 0)
    out, failed = {}, False
    priors = estimation.estimator_priors(sc)
    for name in args.estimator or list(sc.estimators):
        if name not in ESTIMATOR_NAMES:
            raise BadInput(f"calibrate: unknown estimator {name!r}; known: {', '.join(ESTIMATOR_NAMES)}")
        try:
            res = estimation.run_estimator(name, sc, cal, meas, initial, traj.earth, priors)
            out[name] = {
                "status": "ok",
                "truth": imu.has_truth,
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
                kt = np.asarray(e["K_true"], dtype=float)
                for j, (kh, ks) in enumerate(zip(e["K_hat"], e["K_sigma"], strict=True)):
                    cells = [
                        f"{a:+.4e} ± {b:.1e}" + (f" (true {kt[j][i]:+.4e})" if np.isfinite(kt[j][i]) else "")
                        for i, (a, b) in enumerate(zip(kh, ks, strict=True))
                    ]
                    print(f"  gyro {'xyz'[j]}: " + "  ".join(cells))
                obs = e["observability"]
                ratio = (
                    f" (gyro {obs['best_gyro']}: sigma/|K1| = {obs['sigma_over_K1']:.3g})" if "best_gyro" in obs else ""
                )
                print(f"  observability: {obs['regime']}{ratio}")
    return EXIT_FAILURE if failed else EXIT_OK


def _cmd_export(args: argparse.Namespace) -> int:
    from . import simulation
    from .formats import FormatError, write_imu

    imu = _load_imu(args.imu, args.input_format)
    out = _out_folder(args.out) if args.format == "kf-gins" else _out_file(args.out)
    meas: list = []
    wgs84 = False
    if imu.metadata.get("scenario") is not None:
        import trajectories as T

        sc = _file_scenario(imu, args.imu)
        traj = simulation.trajectory_of(sc)
        wgs84 = T.load_spec(sc.trajectory_path).earth == "wgs84"
        meas = simulation.simulate_aiding(sc, traj, traj.earth) if args.format == "kf-gins" else []
    elif args.format == "kf-gins" and imu.has_truth:
        print(f"note: {args.imu} records no scenario: truth.nav is left out (its Earth is unknown)", file=sys.stderr)
    try:
        if args.format == "kf-gins":
            from .formats import kf_gins

            files = kf_gins.write(imu, out, meas, wgs84=wgs84)
        else:
            files = write_imu(imu, out, args.format)
    except FormatError as exc:
        raise BadInput(str(exc)) from None
    info = {"format": args.format, "files": [str(f) for f in files], "n_intervals": imu.n_intervals}
    _print_json(info) if args.json else print(f"wrote {', '.join(info['files'])} ({args.format})")
    return EXIT_OK


# ------------------------------------------------------------------ bench / montecarlo / report
def _cmd_bench(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from . import bench
    from .report import TABLE_LEGEND, format_table, table_rows

    if args.estimator and "none" in args.estimator and len(args.estimator) > 1:
        raise BadInput(f"bench: --estimator none cannot be combined with others (given: {', '.join(args.estimator)})")
    if args.out:
        _out_folder(args.out)
    scenarios = bench.resolve(args.scenario, args.quick)
    if args.estimator:
        chosen = () if args.estimator == ["none"] else tuple(dict.fromkeys(args.estimator))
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
    from .montecarlo import BatchError, SchedulerError, aggregate, run_batch

    out_dir = _out_folder(args.out)
    sc = _scenario(args.scenario, args.quick)
    seeds = list(range(args.first_seed, args.first_seed + args.runs))
    bar = _bar(len(seeds), f"montecarlo {sc.name}", args.quiet or args.json)
    try:
        res = run_batch(
            sc,
            seeds,
            out_dir,
            workers=args.workers,
            scheduler=args.scheduler,
            plots=not args.no_plots,
            on_done=(lambda r: bar.update(1)) if bar is not None else None,
            options={"quick": args.quick},
            connect_timeout_s=args.connect_timeout_s,
        )
    except (BatchError, SchedulerError) as exc:
        raise BadInput(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    agg = aggregate(res.batch_dir)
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


# ------------------------------------------------------------------ study / map
def _cmd_study(args: argparse.Namespace) -> int:
    from . import study as ST
    from .output import dumps
    from .study_report import console_table, write_study_report

    seeds = args.seeds if args.seeds is not None else (ST.QUICK_SEEDS if args.quick else ST.DEFAULT_SEEDS)
    if seeds < 1:
        raise BadInput(f"--seeds {seeds}: the study needs at least 1 seed")
    out_dir = _writable_dir(args.out) if args.out else None
    unit = _existing_file(args.unit, "--unit") if args.unit else None
    names = [*args.environments, *(args.environment or [])]
    for n in names:
        if n.endswith(".toml"):
            _existing_file(n, "--environment")
    try:
        envs = ST.resolve_environments(names, args.quick, args.stress, unit)
    except ST.StudyError as exc:
        raise BadInput(str(exc)) from None
    bar = _bar(seeds * (len(envs) + 1), "study", args.quiet or args.json)
    result = ST.run_study(
        envs,
        list(range(args.first_seed, args.first_seed + seeds)),
        jobs=args.jobs,
        scheduler=args.scheduler,
        sensor_mode=args.sensor_mode,
        unit_preset=unit,
        quick=args.quick,
        on_done=(lambda r: bar.update(1)) if bar is not None else None,
    )
    if bar is not None:
        bar.close()
    if out_dir is not None:
        from ins_sim.core.atomic import atomic_write_text

        atomic_write_text(out_dir / "study.json", dumps(result))
        map_png = None if args.no_map else _study_map(result, out_dir, args.jobs)
        write_study_report(result, out_dir, map_png)
    if args.json:
        print(dumps(result))
    else:
        for env in result["environments"]:
            print(textwrap.fill(env["conclusion"], 120))
        print()
        print(console_table(result))
        if out_dir is not None:
            print(f"study.json, report.md and the figures in {out_dir}")
    failed = [f for env in result["environments"] for f in env["failed"]]
    return EXIT_FAILURE if failed else EXIT_OK


def _study_map(result: dict, out_dir: Path, jobs: int) -> str:
    """The study report's coning overview map for the first lab-calibrated unit's preset, with
    that unit's lab K; the figure's file name in ``out_dir``."""
    import numpy as np

    from ins_sim.sensors.config import load_sensor_config

    from . import error_map as EM

    lab = result["lab_calibrations"][0]
    cfg = load_sensor_config(lab["preset"], {"triad.nav_rate_hz": 1000.0, "triad.mode": "model"})
    grid, arrays = EM.overview_map(cfg, None if lab["K"] is None else np.asarray(lab["K"]), jobs)
    return EM.plot_map(grid, arrays, out_dir / "map-coning.png").name


def _cmd_map(args: argparse.Namespace) -> int:
    import numpy as np

    from ins_sim.sensors.config import load_sensor_config

    from . import error_map as EM
    from .output import dumps
    from .study import calibrate_in_lab

    out_dir = _writable_dir(args.out) if args.out else None
    f = np.geomspace(args.f_min_hz, args.f_max_hz, args.n_frequencies) if args.n_frequencies > 1 else [args.f_min_hz]
    a = np.geomspace(args.a_min, args.a_max, args.n_amplitudes) if args.n_amplitudes > 1 else [args.a_min]
    try:
        grids = [
            EM.MapGrid(k, tuple(float(x) for x in f), tuple(float(x) for x in a), args.duration_s, args.nav_rate_hz)
            for k in (args.kind or list(EM.KINDS))
        ]
        unit = _existing_file(args.unit, "--unit") if args.unit else "navigation-grade"
        cfg = load_sensor_config(unit, {"triad.nav_rate_hz": args.nav_rate_hz, "triad.mode": "model"})
    except (EM.MapError, ValueError) as exc:
        raise BadInput(str(exc)) from None
    K_lab = None if args.no_lab else calibrate_in_lab(unit, quick=args.quick)
    out: dict = {"unit": unit, "lab_K": None if K_lab is None else K_lab.tolist(), "maps": []}
    tables: list[str] = []
    bar = _bar(sum(len(g.frequencies_hz) * len(g.amplitudes_rad_per_s2) for g in grids), "map", args.quiet or args.json)
    for g in grids:
        pts = EM.run_map(g, cfg, K_lab, jobs=args.jobs, on_done=(lambda p: bar.update(1)) if bar is not None else None)
        arrays = EM.map_arrays(g, pts)
        out["maps"].append(EM.map_entry(g, arrays))
        tables.append(EM.map_table(g, arrays) + "\n\n" + EM.map_table(g, arrays, "pos_rms_m"))
        if out_dir is not None:
            EM.plot_map(g, arrays, out_dir / f"map-{g.kind}.png")
        if not args.json:
            print("\n" + tables[-1])
    if bar is not None:
        bar.close()
    if out_dir is not None:
        from ins_sim.core.atomic import atomic_write_text

        atomic_write_text(out_dir / "map.json", dumps(out))
        atomic_write_text(
            out_dir / "map.md",
            "# Free-inertial errors over vibration frequency x amplitude\n\n"
            + "\n\n".join(f"![{g.kind}](map-{g.kind}.png)\n\n```\n{t}\n```" for g, t in zip(grids, tables, strict=True))
            + "\n",
        )
    if args.json:
        print(dumps(out))
    return EXIT_OK


def _writable_dir(path: str) -> Path:
    """``path`` as an output folder, created, and checked writable before any work starts."""
    p = Path(path).resolve()
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"--out {path!r}: cannot create the folder ({exc.strerror})") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise BadInput(f"--out {path!r}: the folder is not writable")
    return p


def _existing_file(path: str, flag: str) -> str:
    if not Path(path).is_file():
        raise BadInput(f"{flag} {path!r}: no such file")
    return str(Path(path).resolve())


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


def _finite_float(text: str) -> float:
    """An argparse type: a finite number (NaN and infinities refused)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number")
    return v


def _cores_flag(p: argparse.ArgumentParser, what: str) -> None:
    """``--jobs/-j``: ``what`` in parallel processes, by default one per core."""
    p.add_argument(
        "--jobs",
        "-j",
        type=_positive_int,
        default=os.cpu_count() or 1,
        help=f"{what} in parallel processes (default: the cores)",
    )


def _format_flag(p: argparse.ArgumentParser, flag: str = "--format") -> None:
    p.add_argument(
        flag,
        choices=["ins-sim", "kf-gins", "euroc", "rosbag2"],
        help="the IMU file's format (default ins-sim: the .npz of 'ins-sim simulate'); kf-gins: a folder or its "
        "imu.txt (truth.nav beside it gives the truth), euroc: data.csv, rosbag2: a bag folder (README, "
        "'Data formats')",
    )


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
    n.add_argument("imu", nargs="?", help="IMU data file (from 'ins-sim simulate', or --format)")
    n.add_argument("--start-s", type=_finite_float, help="start of the window (default: start of the record)")
    n.add_argument("--end-s", type=_finite_float, help="end of the window (default: end of the record)")
    n.add_argument(
        "--trajectory",
        help="navigate error-free increments of this trajectory instead: a catalogue name or a motion spec FILE.toml",
    )
    n.add_argument("--rate-hz", type=_positive_float, default=None, help="IMU rate for --trajectory (default 200)")
    n.add_argument("--duration-s", type=_positive_float, default=None, help="--trajectory: only the first seconds")
    n.add_argument("--coning", choices=["none", "two-sample", "three-sample"], default="two-sample")
    n.add_argument(
        "--scenario", help="scenario NAME_OR_FILE whose trajectory gives the Earth model (default: the file's)"
    )
    n.add_argument(
        "--initial",
        nargs=9,
        type=_finite_float,
        metavar=("LAT_DEG", "LON_DEG", "HEIGHT_M", "V_N", "V_E", "V_D", "ROLL_DEG", "PITCH_DEG", "YAW_DEG"),
        help="initial state for a file without truth (flat Earth: north, east, down m for the first three); "
        "the final state is reported",
    )
    _format_flag(n)
    _common(n)
    n.set_defaults(func=_cmd_navigate)

    c = sub.add_parser("calibrate", help="estimate K (EKF and/or smoother) on the calibration window of an IMU file")
    c.add_argument("imu", help="IMU data file (from 'ins-sim simulate', or --format)")
    c.add_argument(
        "--estimator",
        action="append",
        choices=["ekf", "smoother"],
        help="estimator to run (repeatable; default: the scenario's)",
    )
    c.add_argument(
        "--scenario",
        help="scenario NAME_OR_FILE that gives the aiding plan, the calibration window and the sensor "
        "specification (default: the one the file records; needed for a file that records none)",
    )
    c.add_argument("--quick", action="store_true", help="the --scenario's shortened [quick] form")
    _format_flag(c)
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
    mc.add_argument(
        "--connect-timeout-s",
        type=_positive_float,
        default=10.0,
        help="give up on a --scheduler that is not reachable or not Dask after this long (default 10 s)",
    )
    mc.add_argument("--quick", action="store_true", help="the scenario's shortened [quick] form")
    mc.add_argument("--no-plots", action="store_true", help="skip the per-run PNG plots")
    _common(mc)
    mc.set_defaults(func=_cmd_montecarlo)

    x = sub.add_parser(
        "export",
        help="write an IMU data file in another program's format: kf-gins (KF-GINS/OB_GINS text files), euroc "
        "(EuRoC-style CSV), rosbag2 (a ROS 2 bag of sensor_msgs/Imu, FLU frame)",
    )
    x.add_argument("imu", help="IMU data file (from 'ins-sim simulate', or --input-format)")
    x.add_argument("--format", required=True, choices=["kf-gins", "euroc", "rosbag2"], help="the format written")
    x.add_argument(
        "--out",
        "-o",
        required=True,
        help="kf-gins: a folder (imu.txt, truth.nav, gnss.txt); euroc: a .csv file; rosbag2: a new bag folder",
    )
    _format_flag(x, "--input-format")
    _common(x)
    x.set_defaults(func=_cmd_export)

    r = sub.add_parser("report", help="Markdown report (table + a section per run, plots linked) of a results folder")
    r.add_argument("results", help="folder written by 'bench --out' or 'montecarlo --out'")
    r.add_argument("--out", "-o", help="report file (default: RESULTS/report.md)")
    _common(r)
    r.set_defaults(func=_cmd_report)
    st = sub.add_parser(
        "study",
        help="the answer: per environment, how much navigation error the dynamic error costs a realistic unit and "
        "how much lab calibration, the EKF and the smoother remove (medians and 95%% intervals over units)",
    )
    st.add_argument(
        "environments", nargs="*", metavar="ENVIRONMENT", help="shipped scenario names (default: every environment)"
    )
    st.add_argument(
        "--environment",
        action="append",
        metavar="FILE",
        help="a scenario file or a motion spec file (wrapped in the default field scenario, docs/guide.md); repeatable",
    )
    st.add_argument("--seeds", type=_positive_int, help="units (seeds); default 10, 3 with --quick")
    st.add_argument("--first-seed", type=_nonneg_int, default=0, help="seeds are first-seed .. first-seed+seeds-1")
    st.add_argument("--quick", action="store_true", help="the scenarios' shortened [quick] forms (indicative)")
    st.add_argument("--stress", action="store_true", help="add the amplified-K variants (estimator stress test)")
    _cores_flag(st, "runs")
    st.add_argument("--scheduler", help="Dask distributed scheduler address, e.g. tcp://127.0.0.1:8786")
    st.add_argument("--sensor-mode", choices=["model", "physics"], help="override the scenarios' sensor mode")
    st.add_argument("--unit", help="a sensor preset file: the unit studied (default: each scenario's preset)")
    st.add_argument("--out", "-o", help="write study.json, report.md and the figures here")
    st.add_argument("--no-map", action="store_true", help="leave the coning overview map out of the report")
    _common(st)
    st.set_defaults(func=_cmd_study)

    mp = sub.add_parser(
        "map",
        help="where the dynamic error matters: free-inertial errors over vibration frequency x amplitude, raw vs "
        "true-K and lab-calibrated-K compensated, for one unit",
    )
    mp.add_argument(
        "--kind", action="append", choices=["single_axis", "coning", "sculling"], help="repeatable; default all"
    )
    mp.add_argument("--f-min-hz", type=_positive_float, default=5.0)
    mp.add_argument("--f-max-hz", type=_positive_float, default=200.0)
    mp.add_argument("--n-frequencies", type=_positive_int, default=12)
    mp.add_argument(
        "--a-min", type=_positive_float, default=2.0, help="smallest angular acceleration amplitude, rad/s^2"
    )
    mp.add_argument(
        "--a-max", type=_positive_float, default=100.0, help="largest angular acceleration amplitude, rad/s^2"
    )
    mp.add_argument("--n-amplitudes", type=_positive_int, default=8)
    mp.add_argument("--duration-s", type=_positive_float, default=10.0, help="free-inertial seconds per point")
    mp.add_argument("--nav-rate-hz", type=_positive_float, default=1000.0)
    mp.add_argument("--unit", help="a sensor preset file (default: navigation-grade)")
    mp.add_argument("--no-lab", action="store_true", help="skip the lab calibration (no lab-calibrated-K variant)")
    mp.add_argument("--quick", action="store_true", help="the lab calibration's shortened form")
    _cores_flag(mp, "grid points")
    mp.add_argument("--out", "-o", help="write map.json and map-<kind>.png here")
    _common(mp)
    mp.set_defaults(func=_cmd_map)
    return p


def _terminate(signum: int, frame) -> None:
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def install_signal_handlers() -> dict:
    """SIGTERM raises ``KeyboardInterrupt`` in the main thread, as SIGINT does: the temporary file
    of a write in progress is removed (:func:`ins_sim.core.atomic.atomic_open`'s cleanup), a local
    pool's workers are stopped and a batch's record is rewritten from what is on disk. Returns the
    handlers replaced (for :func:`main` to restore)."""
    old = {signal.SIGTERM: signal.getsignal(signal.SIGTERM)}
    signal.signal(signal.SIGTERM, _terminate)
    return old


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "scheduler", None) and not args.scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://")):
        print(
            f"ins-sim: error: --scheduler {args.scheduler!r}: expected an address such as tcp://host:8786",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    from ins_sim.core.schema import SchemaError

    main_thread = threading.current_thread() is threading.main_thread()
    old = install_signal_handlers() if main_thread else {}
    try:
        return args.func(args)
    except (BadInput, SchemaError) as exc:  # SchemaError: specs, scenarios, sensor configurations
        print(f"ins-sim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        why = f" by {exc}" if str(exc) else ""
        print(f"ins-sim: interrupted{why} (finished runs are kept; rerun to resume)", file=sys.stderr)
        return EXIT_FAILURE
    except Exception as exc:  # a failure while running: say what failed, non-zero exit
        print(f"ins-sim: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
