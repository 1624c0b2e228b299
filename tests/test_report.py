"""Per-run outputs and the Markdown report: files, PNGs, links and the table."""

import json
import re

import numpy as np

from ins_sim.app import bench
from ins_sim.app.report import write_report
from ins_sim.app.scenario import load_scenario

from tiny_scenario import tiny_scenario

TINY = tiny_scenario("tiny-report", 4, ("ekf", "smoother"), ("gnss_position", "gnss_velocity"))


def test_bench_writes_runs_and_a_report_with_embedded_plots(tmp_path):
    p = tmp_path / "tiny-report.toml"
    p.write_text(TINY)
    out = tmp_path / "res"
    res = bench.run_bench([load_scenario(p)], out_dir=out)
    run = out / "tiny-report"
    s = json.loads((run / "summary.json").read_text())
    assert res[0] == s and s["seed"] == 4 and s["config"]["trajectory"] == "sculling-lever-arm"
    assert s["versions"]["numpy"] == np.__version__
    for est in ("ekf", "smoother"):
        assert s["metrics"]["estimators"][est]["status"] in ("ok", "failed")
    with np.load(run / "timeseries.npz") as z:
        assert z["free__raw__dpos_n"].shape[1] == 3
        np.testing.assert_allclose(
            np.linalg.norm(z["free__raw__dpos_n"][-1]),
            s["metrics"]["free_inertial"]["errors"]["raw"]["position_m_final"],
            rtol=1e-12,
        )
    assert {"free_inertial.png", "allan.png", "dynamic_error.png"} <= set(s["plots"])
    for name in s["plots"]:
        assert (run / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "report.md").read_text()
    assert md.count("## tiny-report") == 1 and "| scenario |" in md
    links = re.findall(r"!\[[^]]*\]\(([^)]+)\)", md)
    assert len(links) == len(s["plots"]) and all((out / link).is_file() for link in links)
    again = write_report(out, tmp_path / "elsewhere.md")  # links stay valid from another folder
    for link in re.findall(r"!\[[^]]*\]\(([^)]+)\)", again.read_text()):
        assert (tmp_path / link).is_file()


def test_monte_carlo_report_has_a_seed_column_and_the_aggregate(tmp_path):
    """A batch's report: one row per seed (the seed in its own column) and, per scenario, the
    median RMS over the seeds with its interval, the median equal to that of the rows."""
    from ins_sim.app.montecarlo import run_batch
    from ins_sim.app.report import aggregate_rows, table_rows

    p = tmp_path / "tiny-mc.toml"
    p.write_text(tiny_scenario("tiny-mc", 0, ("ekf",), ("gnss_position",)))
    out = tmp_path / "mc"
    run_batch(load_scenario(p), range(3), out, workers=1, plots=False)
    md = write_report(out).read_text()
    head = next(line for line in md.splitlines() if line.startswith("| scenario |"))
    assert "| seed |" in head
    rows = table_rows([json.loads(x.read_text()) for x in sorted(out.rglob("summary.json"))])
    assert sorted(r["seed"] for r in rows) == [0, 1, 2]
    agg = aggregate_rows(rows)
    assert len(agg) == 1 and agg[0][:3] == ["tiny-mc", "1", "3"]
    median_raw_pos = float(np.median([r["pos_rms_m/raw"] for r in rows]))
    assert agg[0][3].startswith(f"{median_raw_pos:.3g} [")
    assert "## Aggregate over seeds" in md
