"""kalibrot_pin.fleet and ``kalibrot-pin fleet``: the fleet folder, runs that fail campaign by
campaign and resume (locally, on a process pool and on a real Dask cluster on loopback, with the
same numbers), and the drift statistics (against scipy and by Monte Carlo)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import processes
import pytest
from scipy import linalg, stats

from kalibrot_pin.cli import main
from kalibrot_pin.cli._fleet import calibrate_here
from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.files import RESERVATION_MARKER
from kalibrot_pin.fleet import (
    CAMPAIGN_FILE,
    FLEET_FORMAT,
    CalibratedCampaign,
    CampaignRecord,
    calibrate_fleet,
    check_fleet,
    fleet_drift,
    input_hash,
    parameter_test,
    plan_fleet,
    read_fleet,
    read_record,
    read_summary,
    reference_configurations,
    simulate_fleet,
    tip_change,
)
from kalibrot_pin.fleet.campaign import finite
from kalibrot_pin.fleet.drift import _rigid_projector
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.results import read_result

REASONS = {
    "unit slip": "millimetres read as metres",
    "swapped columns": "look swapped",
    "another robot": "another robot",
}


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """3 robots (UR5, Panda, Kinova) x 3 campaigns of 100 configurations: one campaign of each
    corruption, one robot drifting before its last campaign; calibrated in this process."""
    root = tmp_path_factory.mktemp("fleet")
    sim = simulate_fleet(
        root / "FLEET", robots=3, campaigns=3, points=100, corrupt=0.34, drift=0.34, seed=3
    )
    run = calibrate_fleet(
        root / "FLEET", root / "RESULTS", calibrate=calibrate_here, engine="serial"
    )
    return SimpleNamespace(
        root=root, sim=sim, run=run, fleet=root / "FLEET", results=root / "RESULTS"
    )


def _ok_fleet(study: SimpleNamespace, dest: Path, campaigns: int, copies: int = 1) -> Path:
    """A fleet of the first ``campaigns`` calibrated campaigns of the study's robot that has
    the most (the same files), under ``copies`` robot ids ``<robot>``, ``<robot>-1``, ..."""
    ok = {r: [c.campaign for c in study.run.records if c.robot == r and c.status == "ok"]
          for r in study.sim.robots}  # fmt: skip
    robot = max(sorted(ok), key=lambda r: len(ok[r]))
    assert len(ok[robot]) >= campaigns
    for k in range(copies):
        for name in ok[robot][:campaigns]:
            rid = robot if k == 0 else f"{robot}-{k}"
            shutil.copytree(study.fleet / robot / name, dest / rid / name)
    return dest


def _same(a: CampaignRecord | None, b: CampaignRecord | None) -> bool:
    return (
        a is not None
        and b is not None
        and json.dumps(finite(a.to_dict())) == json.dumps(finite(b.to_dict()))
    )


def _numbers(result: Path) -> tuple[dict[str, float], np.ndarray]:
    saved = read_result(result)
    return {p["name"]: p["final"] for p in saved.payload["parameters"]}, saved.covariance


def _same_numbers(a: Path, b: Path) -> None:
    va, ca = _numbers(a)
    vb, cb = _numbers(b)
    assert va.keys() == vb.keys()
    np.testing.assert_allclose([vb[k] for k in va], list(va.values()), rtol=0, atol=1e-9)
    np.testing.assert_allclose(cb, ca, rtol=1e-9, atol=1e-18)


# ----------------------------------------------------------------------------- the folder
def test_the_layout_is_checked_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="fleet folder not found"):
        read_fleet(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="no campaign found"):
        read_fleet(tmp_path / "empty")
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "dataset.json").write_text("{}")
    with pytest.raises(DatasetError, match="a dataset folder, not a fleet"):
        read_fleet(ds)
    bad = tmp_path / "bad"
    (bad / "r1").mkdir(parents=True)
    (bad / "r1" / "dataset.json").write_text("{}")
    with pytest.raises(DatasetError, match=r"r1/dataset.json: a robot folder holds campaign"):
        read_fleet(bad)
    odd = tmp_path / "odd"
    (odd / "robot one" / "2026-01-01").mkdir(parents=True)
    with pytest.raises(DatasetError, match="robot id 'robot one' is not a valid name"):
        read_fleet(odd)


def test_campaigns_sort_by_name_and_other_entries_are_not_robots(tmp_path: Path) -> None:
    for path in ("b/2026-03-01", "b/2026-01-01", "a/x", ".hidden/c", "c"):
        (tmp_path / path).mkdir(parents=True)
    (tmp_path / "README.txt").write_text("notes")
    (tmp_path / "b" / "notes.txt").write_text("notes")
    fleet = read_fleet(tmp_path)
    assert [c.key for c in fleet.campaigns] == ["a/x", "b/2026-01-01", "b/2026-03-01"]
    assert fleet.robots == ("a", "b") and fleet.empty_robots == ("c",)


def test_check_finds_a_broken_campaign_and_another_robot(
    study: SimpleNamespace, tmp_path: Path
) -> None:
    checks = check_fleet(study.fleet)
    assert len(checks) == 9 and all(c.valid for c in checks)  # the corruptions are in the data
    fleet = shutil.copytree(study.fleet, tmp_path / "FLEET")
    robots = sorted(study.sim.robots)
    (fleet / robots[0] / "2026-01-05" / "dataset.json").write_text('{"format": 1')
    shutil.copytree(fleet / robots[1] / "2026-01-05", fleet / robots[2] / "2027-01-01")
    bad = {c.campaign.key: c.error for c in check_fleet(fleet) if not c.valid}
    assert set(bad) == {f"{robots[0]}/2026-01-05", f"{robots[2]}/2027-01-01"}
    assert "describes another robot" in bad[f"{robots[2]}/2027-01-01"]
    assert "dataset.json" in bad[f"{robots[0]}/2026-01-05"]


def test_check_command(
    study: SimpleNamespace, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert main(["fleet", "check", str(study.fleet)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 9 and all(line.startswith("ok ") for line in out)
    fleet = shutil.copytree(study.fleet, tmp_path / "FLEET")
    victim = next(fleet.glob("*/2026-01-12"))
    (victim / "measurements.csv").unlink()
    assert main(["fleet", "check", str(fleet), "--json"]) == 2
    captured = capsys.readouterr()
    rows = json.loads(captured.out)
    assert [r["valid"] for r in rows].count(False) == 1
    assert "1 of 9 campaign(s) are invalid" in captured.err


def test_input_hash_follows_content_not_place_or_time(
    study: SimpleNamespace, tmp_path: Path
) -> None:
    src = next(study.fleet.glob("*/2026-01-05"))
    copy = shutil.copytree(src, tmp_path / "copy")
    os.utime(copy / "measurements.csv", (1, 1))
    assert input_hash(copy) == input_hash(src)
    (copy / "notes.txt").write_text("a new file")
    assert input_hash(copy) != input_hash(src)
    (copy / "notes.txt").unlink()
    text = (copy / "dataset.json").read_text()
    (copy / "dataset.json").write_text(text.replace("Simulated", "simulated"))
    assert input_hash(copy) != input_hash(src)
    assert input_hash(src, ("--model", "offsets")) != input_hash(src)


# ----------------------------------------------------------------------------- a run
def test_corrupted_campaigns_fail_alone_with_their_reason(study: SimpleNamespace) -> None:
    assert len(study.sim.corrupted) == 3
    assert sorted(study.sim.corrupted.values()) == sorted(REASONS)
    for r in study.run.records:
        kind = study.sim.corrupted.get(r.key)
        if kind is None:
            assert r.status == "ok" and r.exit == 0 and r.message is None, r
            assert r.held_out is not None and 0.5 < r.held_out["ratio"] < 2.0
        else:
            assert r.status in ("failed", "refused") and REASONS[kind] in r.message, r
    summary = read_summary(study.results)
    assert summary["format"] == FLEET_FORMAT
    assert summary["counts"] == study.run.counts()
    assert summary["counts"]["ok"] == 6
    assert {f"{c['robot']}/{c['campaign']}": c["status"] for c in summary["campaigns"]} == {
        r.key: r.status for r in study.run.records
    }


def test_a_campaign_is_what_calibrate_does_on_its_folder(
    study: SimpleNamespace, tmp_path: Path
) -> None:
    """The same numbers, exit codes and messages as ``kalibrot-pin calibrate --dataset``."""
    ok = next(r for r in study.run.records if r.status == "ok")
    slip = next(r for r in study.run.records if study.sim.corrupted.get(r.key) == "unit slip")
    for rec in (ok, slip):
        out = tmp_path / rec.robot / rec.campaign
        out.mkdir(parents=True)
        argv = ["calibrate", "--dataset", str(study.fleet / rec.robot / rec.campaign),
                "--out", str(out / "c.urdf"), "--result", str(out / "r.json"), "--quiet"]  # fmt: skip
        assert main(argv) == rec.exit
    _same_numbers(study.results / ok.key / "result.json", tmp_path / ok.key / "r.json")
    assert not (tmp_path / slip.key / "r.json").exists()
    log = (study.results / slip.key / "calibrate.log").read_text()
    assert slip.message in log and log.rstrip().endswith("exit 2")


def test_the_library_default_runs_the_command_in_a_child_process(
    study: SimpleNamespace, tmp_path: Path
) -> None:
    """``calibrate_fleet`` without a calibrate command runs ``python -m kalibrot_pin calibrate``
    per campaign: the same numbers as the command line's in-process run."""
    fleet = _ok_fleet(study, tmp_path / "FLEET", campaigns=1)
    run = calibrate_fleet(fleet, tmp_path / "R", engine="serial")
    (rec,) = run.records
    assert rec.status == "ok" and rec.worker.endswith(f":{os.getpid()}")  # serial: here
    assert rec.cpu_seconds > 0.1  # the child's CPU (an interpreter start and a calibration)
    _same_numbers(study.results / rec.key / "result.json", tmp_path / "R" / rec.key / "result.json")


def test_every_campaign_folder_is_complete(study: SimpleNamespace) -> None:
    for r in study.run.records:
        folder = study.results / r.key
        files = {p.name for p in folder.iterdir() if not p.name.startswith(".")}
        assert files == set(r.outputs) and _same(read_record(folder), r)
        if r.status == "ok":
            assert {"calibrated.urdf", "result.json"} <= files and r.origins
    assert not [p for p in study.results.rglob("*") if "kalibrot-tmp" in p.name]


def test_a_second_run_computes_only_what_changed(study: SimpleNamespace, tmp_path: Path) -> None:
    fleet = shutil.copytree(study.fleet, tmp_path / "FLEET")
    results = shutil.copytree(study.results, tmp_path / "RESULTS")
    before = {p: p.stat().st_mtime_ns for p in results.rglob("*") if p.is_file()}
    run = calibrate_fleet(fleet, results, calibrate=calibrate_here, engine="serial")
    assert run.computed == frozenset() and run.engine == "none"
    assert all(_same(a, b) for a, b in zip(run.records, study.run.records, strict=True))
    changed = next(r for r in study.run.records if r.status == "ok")
    ds = fleet / changed.key / "dataset.json"
    ds.write_text(ds.read_text().replace("Simulated", "Re-measured"))
    run = calibrate_fleet(fleet, results, calibrate=calibrate_here, engine="serial")
    assert run.computed == {changed.key}
    after = {p: p.stat().st_mtime_ns for p in results.rglob("*") if p.is_file()}
    moved = {p.relative_to(results).parent.as_posix() for p in before if after.get(p) != before[p]}
    assert moved == {".", changed.key}  # fleet.json and the campaign changed
    jobs, kept = plan_fleet(read_fleet(fleet), results, calibrate=calibrate_here, force=True)
    assert len(jobs) == 9 and not kept


def _crash(folder: str, urdf: str, result: str) -> tuple[int, str]:
    raise RuntimeError("the worker's disk is gone")


def test_a_crash_fails_its_campaign_and_is_retried(study: SimpleNamespace, tmp_path: Path) -> None:
    fleet = _ok_fleet(study, tmp_path / "FLEET", campaigns=1)
    run = calibrate_fleet(fleet, tmp_path / "RESULTS", calibrate=_crash, engine="serial")
    (rec,) = run.records
    assert rec.status == "failed" and rec.exit is None and rec.retry
    assert rec.message == "RuntimeError: the worker's disk is gone"
    assert "Traceback" in (tmp_path / "RESULTS" / rec.key / "calibrate.log").read_text()
    jobs, kept = plan_fleet(read_fleet(fleet), tmp_path / "RESULTS", calibrate=calibrate_here)
    assert [j.key for j in jobs] == [rec.key] and not kept
    # a deterministic failure (bad data, exit 2) is not retried
    slip = next(r for r in study.run.records if r.exit == 2)
    assert not slip.retry


def test_calibrate_command_exit_codes_and_errors(study: SimpleNamespace, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    assert main(["fleet", "calibrate", str(study.fleet), "--out", str(study.fleet / "R")]) == 2
    assert "must be apart" in capsys.readouterr().err
    assert main(["fleet", "calibrate", str(tmp_path / "no"), "--out", str(tmp_path / "R")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "fleet folder not found" in err
    argv = ["fleet", "calibrate", str(study.fleet), "--out", str(tmp_path / "R"), "--workers", "0"]
    assert main(argv) == 2
    assert "--workers: expected an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "R").exists()
    # every campaign kept: the exit code still says that some are not calibrated
    results = shutil.copytree(study.results, tmp_path / "RESULTS")
    assert main(["fleet", "calibrate", str(study.fleet), "--out", str(results), "--quiet"]) == 1
    assert capsys.readouterr() == ("", "")


# ----------------------------------------------------------------------------- engines
def test_the_process_pool_gives_the_same_numbers(study: SimpleNamespace, tmp_path: Path) -> None:
    fleet = _ok_fleet(study, tmp_path / "FLEET", campaigns=2)
    run = calibrate_fleet(fleet, tmp_path / "R", calibrate=calibrate_here, engine="processes",
                          workers=2)  # fmt: skip
    assert run.engine == "processes" and run.workers == 2 and run.all_ok
    assert len({r.worker for r in run.records}) == 2  # two processes, neither this one
    assert all(not r.worker.endswith(f":{os.getpid()}") for r in run.records)
    for r in run.records:
        _same_numbers(study.results / r.key / "result.json", tmp_path / "R" / r.key / "result.json")


@pytest.mark.skipif(not processes.HAS_PROC, reason="needs Linux /proc")
def test_a_real_dask_cluster_on_loopback_gives_the_same_numbers(
    study: SimpleNamespace, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("distributed")
    from dask_cluster import loopback_cluster

    fleet = _ok_fleet(study, tmp_path / "FLEET", campaigns=2)
    with loopback_cluster(tmp_path / "cluster", workers=1) as cluster:
        address = str(cluster["address"])
        assert address.startswith("tcp://127.0.0.1:")
        argv = [
            "fleet",
            "calibrate",
            str(fleet),
            "--out",
            str(tmp_path / "R"),
            "--scheduler",
            address,
        ]
        assert main(argv) == 0
        listening = set()
        for proc in [cluster["scheduler"], *cluster["workers"]]:  # type: ignore[list-item]
            for pid in [proc.pid, *processes.children(proc.pid)]:
                listening |= {a for a, _ in processes.listening(pid)}
        assert listening == {"127.0.0.1"}
    out = capsys.readouterr().out
    assert "on 1 dask worker(s)" in out
    summary = read_summary(tmp_path / "R")
    assert summary["scheduler"] == address and summary["engine"] == "dask"
    for c in summary["campaigns"]:
        key = f"{c['robot']}/{c['campaign']}"
        assert not c["worker"].endswith(f":{os.getpid()}")
        _same_numbers(study.results / key / "result.json", tmp_path / "R" / key / "result.json")
    assert all(processes.wait_gone(pid, 30) for pid in cluster["pids"])  # type: ignore[attr-defined]


def test_without_dask_local_runs_use_a_process_pool(monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str],
                                                    study: SimpleNamespace, tmp_path: Path) -> None:  # fmt: skip
    from kalibrot_pin.fleet import _engines

    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed: ImportError
    assert not _engines.dask_available()
    engine = _engines.open_engine("auto", 1)
    assert engine.name == "processes"
    engine.close()
    with pytest.raises(ProblemError, match=r"needs Dask distributed: pip install -e '\.\[fleet\]'"):
        _engines.open_engine(scheduler="tcp://127.0.0.1:1")
    argv = ["fleet", "calibrate", str(study.fleet), "--out", str(tmp_path / "R"),
            "--scheduler", "tcp://127.0.0.1:1"]  # fmt: skip
    assert main(argv) == 2
    assert "pip install -e '.[fleet]'" in capsys.readouterr().err


def test_import_kalibrot_pin_does_not_import_dask() -> None:
    code = "import sys, kalibrot_pin, kalibrot_pin.fleet, kalibrot_pin.cli; " \
        "print(sorted(m for m in ('dask', 'distributed') if m in sys.modules))"  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# ----------------------------------------------------------------------------- resume
REAPER = """
import ctypes, os, subprocess, sys
ctypes.CDLL(None).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER: orphans come to us
child = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
print(child.pid, flush=True)
while True:  # reap every descendant, as init does; end when none is left
    try:
        os.wait()
    except ChildProcessError:
        break
"""
"""A stand-in for the init process of a real machine (this container's does not reap the
orphans of a killed process: they would stay zombies, and a zombie's PID counts as alive)."""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs Linux (prctl, /proc)")
def test_a_run_killed_half_way_resumes_without_recomputing(
    study: SimpleNamespace, tmp_path: Path
) -> None:
    """SIGKILL after the first campaign is written: no process is left behind, no campaign
    half-written, and the next run computes only the rest."""
    fleet = _ok_fleet(study, tmp_path / "FLEET", campaigns=2, copies=3)  # 6 campaigns
    every = {c.key for c in read_fleet(fleet).campaigns}
    results = tmp_path / "RESULTS"
    cmd = [sys.executable, "-c", REAPER, sys.executable, "-m", "kalibrot_pin", "fleet",
           "calibrate", str(fleet), "--out", str(results), "--workers", "1", "--quiet"]  # fmt: skip
    reaper = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        assert reaper.stdout is not None
        fleet_pid = int(reaper.stdout.readline())
        deadline = time.monotonic() + 240
        while not list(results.glob(f"*/*/{CAMPAIGN_FILE}")):
            assert reaper.poll() is None and time.monotonic() < deadline, "no campaign written"
            time.sleep(0.05)
        os.kill(fleet_pid, signal.SIGKILL)
        reaper.wait(60)  # it ends once the workers, orphaned, have ended too
    finally:
        for pid in [reaper.pid, *processes.children(reaper.pid)]:
            processes.kill(pid)
    done = {p.parent.relative_to(results).as_posix() for p in results.glob(f"*/*/{CAMPAIGN_FILE}")}
    assert 1 <= len(done) < 6
    for folder in (p for p in results.glob("*/*") if not p.name.startswith(".")):
        # complete, or only reserved by the killed run (taken over by the next): never half-written
        names = {p.name for p in folder.iterdir()}
        assert CAMPAIGN_FILE in names or names == {RESERVATION_MARKER}, names
    stamps = {p: p.stat().st_mtime_ns for key in done for p in (results / key).iterdir()}
    assert main(["fleet", "calibrate", str(fleet), "--out", str(results), "--workers", "1",
                 "--quiet"]) == 0  # fmt: skip
    summary = read_summary(results)
    computed = {f"{c['robot']}/{c['campaign']}" for c in summary["campaigns"] if c["computed"]}
    assert computed == every - done
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    leftovers = ("kalibrot-tmp", "kalibrot-old", RESERVATION_MARKER)
    assert not [p for p in results.rglob("*") if any(w in p.name for w in leftovers)]
    assert all((results / key / CAMPAIGN_FILE).is_file() for key in every)


# ----------------------------------------------------------------------------- drift
def _fake(values: dict[str, float], C: np.ndarray, *, prior: tuple[str, ...] = (),
          model: str = "geometry", campaign: str = "c") -> CalibratedCampaign:  # fmt: skip
    names = tuple(values)
    dh = SimpleNamespace(parameter_names=tuple(n for n in names if not n.startswith("frame")),
                         joint_names=("j1", "j2"))  # fmt: skip
    saved = SimpleNamespace(
        model=dh, covariance=C, covariance_names=names,
        payload={"parameters": [{"name": n, "final": v} for n, v in values.items()],
                 "prior_determined": list(prior)},
    )  # fmt: skip
    record = CampaignRecord("r", campaign, "ok", 0, None, "h", model=model)
    return CalibratedCampaign("r", campaign, Path("."), record, saved)


def _spd(rng: np.random.Generator, k: int) -> np.ndarray:
    A = rng.normal(size=(k, k)) * np.logspace(-6, -3, k)  # lengths and angles of many scales
    return A @ A.T + np.diag(np.full(k, 1e-14))


def test_the_test_is_the_chi_square_of_the_robot_parameters() -> None:
    rng = np.random.default_rng(0)
    names = [f"p{i}" for i in range(6)] + ["frame_x"]
    Ca, Cb = _spd(rng, 7), _spd(rng, 7)
    xa, xb = rng.normal(size=7) * 1e-3, rng.normal(size=7) * 1e-3
    xb[-1] += 5.0  # the sensor frame moved: not a robot parameter
    a = _fake(dict(zip(names, xa, strict=True)), Ca)
    b = _fake(dict(zip(names, xb, strict=True)), Cb)
    t = parameter_test(a, b, 0.01)
    d = (xb - xa)[:6]
    assert t.compared and t.dof == 6 and t.names == tuple(names[:6])
    np.testing.assert_allclose(t.statistic, d @ linalg.solve(Ca[:6, :6] + Cb[:6, :6], d), rtol=1e-9)
    assert t.threshold == pytest.approx(stats.chi2.isf(0.01, 6))
    assert t.p_value == pytest.approx(stats.chi2.sf(t.statistic, 6))
    # a parameter only the prior determines is not compared
    a2 = _fake(dict(zip(names, xa, strict=True)), Ca, prior=("p5",))
    b2 = _fake(dict(zip(names, xb, strict=True)), Cb, prior=("p5",))
    assert parameter_test(a2, b2).dof == 5
    # nested models (one estimated p0 too): the parameters both estimated, marginal blocks
    c = _fake(dict(zip(names[1:], xb[1:], strict=True)), Cb[1:, 1:], model="compliance")
    t = parameter_test(a, c)
    d = (xb - xa)[1:6]
    assert t.compared and t.dof == 5 and "also estimated p0" in t.note
    np.testing.assert_allclose(
        t.statistic, d @ linalg.solve(Ca[1:6, 1:6] + Cb[1:6, 1:6], d), rtol=1e-9
    )
    # neither set holds the other: different gauges, no test, and why
    names_e = [*names[1:6], "q9", "frame_x"]
    e = _fake(dict(zip(names_e, xb, strict=True)), Cb, model="offsets")
    t = parameter_test(a, e)
    assert not t.compared and not t.rejects and "only in c: p0" in t.reason and "q9" in t.reason


def test_the_false_alarm_rate_is_the_one_stated() -> None:
    """Two calibrations of one robot drawn from their covariances: the test rejects at its
    stated rate (Monte Carlo, 4000 pairs, 11 parameters)."""
    rng = np.random.default_rng(1)
    k, n, alpha = 11, 4000, 0.05
    Ca, Cb = _spd(rng, k), _spd(rng, k)
    truth = rng.normal(size=k) * 1e-3
    La, Lb = np.linalg.cholesky(Ca), np.linalg.cholesky(Cb)
    names = [f"p{i}" for i in range(k)]
    rejected = 0
    for _ in range(n):
        a = _fake(dict(zip(names, truth + La @ rng.normal(size=k), strict=True)), Ca)
        b = _fake(dict(zip(names, truth + Lb @ rng.normal(size=k), strict=True)), Cb)
        rejected += parameter_test(a, b, alpha).rejects
    lo, hi = stats.binom.ppf([1e-4, 1 - 1e-4], n, alpha)
    assert lo <= rejected <= hi, rejected
    # and a drift of 6 sigma along one parameter is found every time
    shift = np.zeros(k)
    shift[3] = 6 * np.sqrt(Ca[3, 3] + Cb[3, 3])
    a = _fake(dict(zip(names, truth, strict=True)), Ca)
    b = _fake(dict(zip(names, truth + shift, strict=True)), Cb)
    assert parameter_test(a, b, alpha).rejects


def test_the_tip_change_ignores_a_rigid_move_of_the_robot(study: SimpleNamespace) -> None:
    rec = next(r for r in study.run.records if r.status == "ok")
    saved = read_result(study.results / rec.key / "result.json")
    base = CalibratedCampaign(rec.robot, rec.campaign, study.results, rec, saved)
    q = reference_configurations(saved.model)
    from kalibrot_pin.geometry import se3

    T = se3.transform(se3.exp3(np.array([0.1, -0.2, 0.3])), np.array([0.5, 0.2, -0.1]))
    moved = SimpleNamespace(
        **{**saved.__dict__, "model": saved.model.replace(base=T @ saved.model.base)}
    )
    tip = tip_change(base, CalibratedCampaign(rec.robot, "b", study.results, rec, moved), q)
    assert tip.max < 1e-9 and tip.configurations == len(q) == 100
    assert 0 < tip.expected_rms < 1e-3  # what the two covariances allow
    x = saved.model.vector.copy()
    x[saved.model.parameter_names.index("a2")] += 5e-4
    grown = SimpleNamespace(**{**saved.__dict__, "model": saved.model.with_vector(x)})
    tip = tip_change(base, CalibratedCampaign(rec.robot, "b", study.results, rec, grown), q)
    # the alignment is the best rigid one (Kabsch): below the unaligned RMS, but a longer
    # link is no rigid motion
    raw = (
        forward_kinematics(grown.model, q).positions - forward_kinematics(saved.model, q).positions
    )
    unaligned = float(np.sqrt(np.mean(np.sum(raw**2, axis=1))))
    assert 0.2 * unaligned < tip.rms <= unaligned and tip.rms < tip.max
    p = np.random.default_rng(2).normal(size=(20, 3))
    P = _rigid_projector(p)
    w, t = np.array([0.3, -0.1, 0.2]), np.array([1.0, 2.0, 3.0])
    rigid = (np.cross(w, p - p.mean(axis=0)) + t).ravel()  # a small rigid motion of the points
    np.testing.assert_allclose(P @ rigid, 0, atol=1e-12)
    np.testing.assert_allclose(P @ P, P, atol=1e-12)


def test_drift_finds_the_injected_drift_and_nothing_else(study: SimpleNamespace) -> None:
    drift = fleet_drift(study.results)
    ((robot, injected),) = study.sim.drifts.items()
    assert drift.drifted == [robot]
    for rid, d in drift.robots.items():
        calibrated = sum(s == "ok" for _, s in d.campaigns)
        assert len(d.changes) == max(0, calibrated - 1), rid
        for c in d.changes:
            assert c.test.compared, c.test.reason
            expected = rid == robot and c.after >= injected.campaign > c.before
            assert c.drifted == expected, (rid, c.before, c.after, c.test.p_value)
            if expected:
                assert c.reasons[0].startswith("parameters: chi-square")
                assert c.tip.max > 3 * c.tip.expected_rms
                link = int(injected.parameter.removeprefix("a").removeprefix("theta"))
                names = [j.joint for j in c.worst_joints(2)]
                model = study.sim.robots[robot]
                joints = read_result(
                    study.results / robot / c.after / "result.json"
                ).model.joint_names
                downstream = joints[link] if injected.kind == "length" else joints[link - 1]
                assert downstream in names, (model, injected, names)


def test_drift_command_json_text_and_page(study: SimpleNamespace, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    (robot,) = study.sim.drifts
    page = tmp_path / "drift.html"
    assert main(["fleet", "drift", str(study.results), "--json", "--html", str(page)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "kalibrot-pin/fleet-drift@1" and doc["false_alarm"] == 0.01
    assert set(doc["robots"]) == set(study.sim.robots)
    assert doc["robots"][robot]["drifted"] is True and doc["drifted"] == [robot]
    change = doc["robots"][robot]["changes"][-1]
    assert {"before", "after", "drifted", "test", "tip", "joints"} <= set(change)
    assert change["joints"] and {"translation", "translation_std", "zero_offset"} <= set(
        change["joints"][0]
    )
    html = page.read_text()
    assert html.startswith("<!DOCTYPE html>") and all(r in html for r in study.sim.robots)
    first_row = html.index("<tr class=", html.index("<h2>Robots</h2>"))
    assert html.index(robot, first_row) < min(
        html.index(r, first_row) for r in study.sim.robots if r != robot
    )
    assert main(["fleet", "drift", str(study.results), "--html", str(page)]) == 2  # exists
    capsys.readouterr()
    assert main(["fleet", "drift", str(study.results), "--tolerance", "0.000001"]) == 0
    text = capsys.readouterr().out
    compared = sum(bool(d["changes"]) for d in doc["robots"].values())
    assert f"{len(study.sim.robots)} robot(s), {compared} drifted" in text
    assert main(["fleet", "drift", str(tmp_path)]) == 2
    assert "no campaign record" in capsys.readouterr().err


def test_every_fleet_subcommand_ends_with_runnable_examples(
    capsys: pytest.CaptureFixture[str],
) -> None:
    for sub in ("simulate", "check", "calibrate", "drift"):
        assert main(["fleet", sub, "--help"]) == 0
        text = capsys.readouterr().out.rstrip("\n")
        tail = text[text.rindex("\nexamples:\n") + 1 :].splitlines()
        assert tail[0] == "examples:" and 2 <= len(tail) - 1 <= 4
        assert all(line.startswith("  kalibrot-pin fleet ") for line in tail[1:])
        assert tail[1].startswith("  kalibrot-pin fleet simulate ")
