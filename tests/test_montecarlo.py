"""Monte Carlo batches: local pool and Dask give bit-identical results for the same seeds; an
interrupted batch resumes without redoing finished runs; a failed run is reported and the
others are kept."""

import json

import pytest

from ins_sim.app import montecarlo as MC
from ins_sim.app.scenario import load_scenario

from tiny_scenario import tiny_scenario

TINY = tiny_scenario("tiny", 5)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    p = tmp_path_factory.mktemp("sc") / "tiny.toml"
    p.write_text(TINY)
    return load_scenario(p)


def _metrics(batch_dir):
    return {seed: json.dumps(s["metrics"], sort_keys=True) for seed, s in MC.load_summaries(batch_dir).items()}


def test_local_pool_and_dask_give_identical_results(tiny, tmp_path):
    distributed = pytest.importorskip("distributed")
    seeds = [0, 1, 2]
    local = MC.run_batch(tiny, seeds, tmp_path / "local", workers=2, plots=False)
    assert sorted(local.done) == seeds and local.ok
    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=2, dashboard_address=None) as cl:
        with distributed.Client(cl) as client:
            dask = MC.run_batch(tiny, seeds, tmp_path / "dask", scheduler=client, plots=False)
    assert sorted(dask.done) == seeds
    a, b = _metrics(tmp_path / "local"), _metrics(tmp_path / "dask")
    assert a == b  # bit-identical: JSON of every float equal
    assert len(set(a.values())) == 3  # and the seeds do differ
    s = MC.load_summaries(tmp_path / "local")[1]
    assert s["seed"] == 1 and set(s["wall_s"]) >= {"simulate", "aiding", "ekf", "free_inertial"}
    assert (tmp_path / "local" / "seed-000001" / "timeseries.npz").is_file()


class Stop(Exception):
    pass


def test_interrupted_batch_resumes_without_redoing_finished_runs(tiny, tmp_path):
    seeds = [10, 11, 12, 13]
    seen = []

    def stop_after_two(rec):
        seen.append(rec["seed"])
        if len(seen) == 2:
            raise Stop  # the batch dies here (as a killed process would, after two runs were stored)

    with pytest.raises(Stop):
        MC.run_batch(tiny, seeds, tmp_path, workers=0, plots=False, on_done=stop_after_two)
    finished = {p.parent.name: p.stat().st_mtime_ns for p in tmp_path.glob("seed-*/summary.json")}
    assert len(finished) == 2
    assert not list(tmp_path.rglob("*.tmp"))  # nothing half-written left behind
    again = []
    res = MC.run_batch(tiny, seeds, tmp_path, workers=0, plots=False, on_done=lambda r: again.append(r["seed"]))
    assert sorted(res.skipped) == sorted(seen) and sorted(again) == sorted(set(seeds) - set(seen))
    for name, mtime in finished.items():  # the finished runs were not rewritten
        assert (tmp_path / name / "summary.json").stat().st_mtime_ns == mtime
    state = json.loads((tmp_path / "batch.json").read_text())
    assert {int(k) for k, v in state["runs"].items() if v["status"] != "failed"} == set(seeds)
    assert MC.aggregate(tmp_path)["n_runs"] == 4


def test_a_failed_run_is_reported_and_the_others_kept(tiny, tmp_path, monkeypatch):
    real = MC.run_scenario

    def flaky(sc, *a, **k):
        if sc.seed == 21:
            raise RuntimeError("injected failure")
        return real(sc, *a, **k)

    monkeypatch.setattr(MC, "run_scenario", flaky)
    res = MC.run_batch(tiny, [20, 21, 22], tmp_path, workers=0, plots=False)
    assert sorted(res.done) == [20, 22] and list(res.failed) == [21]
    assert "injected failure" in res.failed[21]
    assert "injected failure" in (tmp_path / "seed-000021" / "error.json").read_text()
    monkeypatch.setattr(MC, "run_scenario", real)
    retry = MC.run_batch(tiny, [20, 21, 22], tmp_path, workers=0, plots=False)
    assert retry.done == [21] and sorted(retry.skipped) == [20, 22]
    assert not (tmp_path / "seed-000021" / "error.json").exists()
