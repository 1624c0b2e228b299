"""Monte Carlo batches: a real Dask cluster (started here on 127.0.0.1) and the local pool give
bit-identical results for the same seeds, whatever the workers' folder; an interrupted batch
(an exception, or SIGTERM to the command) resumes without redoing finished runs and leaves no
worker computing; a batch folder of another batch is refused; a scheduler that is not reachable
or not Dask fails within the connect timeout; a failed run is reported and the others kept."""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest

from ins_sim.app import montecarlo as MC
from ins_sim.app.cli import EXIT_BAD_INPUT, EXIT_OK, main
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


def _strict(text: str):
    def refuse(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def _montecarlo(capsys, *argv: str) -> dict:
    assert main(["montecarlo", *argv, "--json", "--quiet", "--no-plots"]) == EXIT_OK
    return _strict(capsys.readouterr().out)


def test_dask_cluster_with_a_relative_out_matches_the_local_pool(tmp_path, monkeypatch, capsys):
    distributed = pytest.importorskip("distributed")
    sc = tmp_path / "tiny.toml"
    sc.write_text(TINY)
    worker_cwd, client_cwd = tmp_path / "worker-cwd", tmp_path / "client-cwd"
    worker_cwd.mkdir()
    client_cwd.mkdir()
    t0 = time.perf_counter()
    monkeypatch.chdir(worker_cwd)  # the worker processes start here ...
    with distributed.LocalCluster(
        host="127.0.0.1", n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        monkeypatch.chdir(client_cwd)  # ... the command runs here, with a relative --out
        dask = _montecarlo(capsys, str(sc), "--runs", "3", "--out", "rel_out", "--scheduler", cluster.scheduler_address)
    local = _montecarlo(capsys, str(sc), "--runs", "3", "--out", "local", "--workers", "1")
    wall = time.perf_counter() - t0
    assert sorted(dask["done"]) == [0, 1, 2] and sorted(local["done"]) == [0, 1, 2]
    assert dask["batch_dir"] == str(client_cwd / "rel_out")
    assert not list(worker_cwd.iterdir())  # the workers wrote nothing of their own
    assert dask["aggregate"]["n_runs"] == 3 and dask["aggregate"] == local["aggregate"]
    a, b = _metrics(client_cwd / "rel_out"), _metrics(client_cwd / "local")
    assert a == b and len(set(a.values())) == 3  # bit-identical per seed; the seeds do differ
    for f in [client_cwd / "rel_out" / "batch.json", *(client_cwd / "rel_out").glob("seed-*/summary.json")]:
        _strict(f.read_text())  # strict JSON: no bare NaN
    assert (client_cwd / "rel_out" / "seed-000001" / "timeseries.npz").is_file()
    print(f"dask vs local pool: {wall:.1f} s")


#: a slower tiny scenario (about a second a run), so that SIGTERM lands in the middle of a batch
SLOW = TINY.replace("duration_s = 2.0", "duration_s = 40.0").replace("nav_rate_hz = 200.0", "nav_rate_hz = 400.0")


def _descendants(pid: int) -> set[int]:
    """The processes below ``pid`` (from /proc: each process's parent id)."""
    parents = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            parents[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = {c for c, pp in parents.items() if pp == p}
        todo += list(kids - out)
        out |= kids
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie computes nothing


def test_sigterm_stops_the_pool_and_a_rerun_resumes_to_the_same_aggregate(tmp_path, capsys):
    sc = tmp_path / "slow.toml"
    sc.write_text(SLOW)
    out = tmp_path / "batch"
    argv = ["montecarlo", str(sc), "--runs", "3", "--out", str(out), "--workers", "1", "--no-plots", "--quiet"]
    log = tmp_path / "stderr.txt"
    with open(log, "w") as err:
        p = subprocess.Popen([sys.executable, "-m", "ins_sim.app.cli", *argv], stderr=err)
    children: set[int] = set()
    try:
        deadline = time.monotonic() + 90
        while not list(out.glob("seed-*/summary.json")):
            assert p.poll() is None and time.monotonic() < deadline, "the batch ended before its first seed"
            children |= _descendants(p.pid)
            time.sleep(0.02)
        children |= _descendants(p.pid)
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=30) != 0
        time.sleep(0.2)
        left = [c for c in children if _alive(c)]
    finally:
        for c in children:  # this test's own processes only, by id
            if _alive(c):
                os.kill(c, signal.SIGKILL)
    assert "interrupted" in log.read_text()
    assert children and not left, "a worker outlived the command"
    state = _strict((out / "batch.json").read_text())
    finished = {int(d.parent.name[5:]) for d in out.glob("seed-*/summary.json")}
    assert 1 <= len(finished) < 3 and {int(k) for k, v in state["runs"].items() if v["status"] == "ok"} == finished
    assert not list(out.rglob("*.tmp"))
    resumed = _montecarlo(capsys, str(sc), "--runs", "3", "--out", str(out), "--workers", "0")
    assert sorted(resumed["skipped_finished"]) == sorted(finished) and len(resumed["done"]) == 3 - len(finished)
    whole = _montecarlo(capsys, str(sc), "--runs", "3", "--out", str(tmp_path / "whole"), "--workers", "0")
    assert resumed["aggregate"] == whole["aggregate"] and resumed["aggregate"]["n_runs"] == 3


def _listener(respond: bytes | None):
    """A TCP server on 127.0.0.1 that is not Dask: it accepts, reads, and answers ``respond``
    (an HTTP error, as ``python3 -m http.server`` does) or nothing."""
    srv = socket.create_server(("127.0.0.1", 0))
    srv.settimeout(0.2)
    stop = threading.Event()

    def serve():
        conns = []
        while not stop.is_set():
            try:
                c, _ = srv.accept()
            except TimeoutError:
                continue
            conns.append(c)
            if respond is not None:
                c.recv(65536)
                c.sendall(respond)
        for c in conns:
            c.close()
        srv.close()

    threading.Thread(target=serve, daemon=True).start()
    return f"tcp://127.0.0.1:{srv.getsockname()[1]}", stop


@pytest.mark.parametrize("kind", ["http", "silent", "closed"])
def test_a_scheduler_that_is_not_dask_fails_within_the_timeout(tmp_path, capsys, kind):
    if kind == "closed":
        s = socket.create_server(("127.0.0.1", 0))
        address, stop = f"tcp://127.0.0.1:{s.getsockname()[1]}", threading.Event()
        s.close()
    else:
        address, stop = _listener(b"HTTP/1.0 400 Bad request\r\n\r\n" if kind == "http" else None)
    sc = tmp_path / "tiny.toml"
    sc.write_text(TINY)
    t0 = time.perf_counter()
    try:
        code = main(
            [
                "montecarlo",
                str(sc),
                "--runs",
                "1",
                "--out",
                str(tmp_path / "b"),
                "--scheduler",
                address,
                "--connect-timeout-s",
                "3",
                "--quiet",
            ]
        )
    finally:
        stop.set()
    wall = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert code == EXIT_BAD_INPUT and address in err and "--scheduler" in err, err
    assert wall < 15.0, wall
    assert not list((tmp_path / "b").glob("seed-*"))


def test_a_batch_folder_of_another_batch_is_refused(tiny, tmp_path, capsys):
    sc = tmp_path / "tiny.toml"
    sc.write_text(TINY)
    out = tmp_path / "batch"
    assert (
        main(["montecarlo", str(sc), "--runs", "1", "--out", str(out), "--quiet", "--no-plots", "--workers", "0"]) == 0
    )
    capsys.readouterr()
    cases = [
        ([str(sc), "--quick"], "options.quick"),
        ([str(sc)], "options.plots"),  # with plots this time
        ([str(tmp_path / "other.toml")], "scenario.name"),
    ]
    (tmp_path / "other.toml").write_text(TINY.replace('name = "tiny"', 'name = "other"'))
    for extra, what in cases:
        argv = ["montecarlo", *extra, "--runs", "2", "--out", str(out), "--quiet", "--workers", "0"]
        if "options.plots" not in what:
            argv.append("--no-plots")
        assert main(argv) == EXIT_BAD_INPUT
        err = capsys.readouterr().err
        assert str(out) in err and what in err, err
    assert not (out / "seed-000001").exists()  # nothing was run into it
    with pytest.raises(MC.BatchError, match=r"calibration\.duration_s"):
        MC.run_batch(replace(tiny, calibration_duration_s=1.5), [0], out, workers=0, plots=False)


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
