"""EKF consistency over Monte Carlo seeds on a shipped scenario; the statistics are
:mod:`ins_sim.app.consistency`.

    python benchmarks/ekf_consistency.py lab-calibration --seeds 30 [--jobs 2] [--quick]
    python benchmarks/ekf_consistency.py sculling-lever-arm-amplified --seeds 30 [--unit-population]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ins_sim.app.consistency import report, run_seeds, summarise
from ins_sim.app.output import dumps
from ins_sim.core.atomic import atomic_write_text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--seeds", type=int, default=30, help="number of seeds (0 .. N-1)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="the scenario's [quick] windows")
    ap.add_argument(
        "--unit-population",
        action="store_true",
        help="draw the unit's scale factors and misalignments per seed (ins_sim.app.consistency)",
    )
    ap.add_argument("--json", help="also write the summary here")
    args = ap.parse_args()
    t0 = time.perf_counter()
    s = summarise(
        run_seeds(
            args.scenario,
            range(args.first_seed, args.first_seed + args.seeds),
            args.quick,
            args.unit_population,
            args.jobs,
        )
    )
    print(report(args.scenario + (" (unit population)" if args.unit_population else ""), s))
    print(f"  elapsed {time.perf_counter() - t0:.0f} s with {args.jobs} processes")
    if args.json:
        atomic_write_text(Path(args.json), dumps(s))


if __name__ == "__main__":
    main()
