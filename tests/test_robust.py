"""Monte Carlo, sweeps and survival maps (issue 15): samples that depend only on the study's
seed and their index; serial, Dask and resumed sweeps that write the same file; a survival
interval that holds the truth; maps whose edges behave as they say."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from upright.errors import ConfigError, ParameterError
from upright.robust import maps
from upright.robust.monte_carlo import Study, run_sample, summarize, wilson
from upright.robust.sweep import read_samples, sweep

ROBUST = """
[robust]
samples = {samples}
duration = 2.0
sensed = false
chunk = {chunk}
"disturbance[0].impulse" = {{dist = "uniform", low = 0.0, high = 1.5}}
com_height = {{dist = "normal", rel_sigma = 0.1}}
"x0[0]" = {{dist = "uniform", low = -0.01, high = 0.01}}
"""


_TEXTS: dict[str, str] = {}


def _seed_config(tmp: Path, robot: str = "seed") -> str:
    """``upright init --robot ROBOT``'s file (made once), its push at 0.5 s."""
    if robot not in _TEXTS:
        from upright.app.template import config_template

        text = config_template(robot)  # type: ignore[arg-type]
        _TEXTS[robot] = text[:text.index("\n# [robust]")] + "\n"  # the tests write their own
    return _TEXTS[robot].replace("time = 5.0 ", "time = 0.5 ")


@pytest.fixture(scope="module")
def cheap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The seed's robot on its true state (no sensors: fast), pushed by 0–1.5 N·s at 0.5 s."""
    tmp = tmp_path_factory.mktemp("cheap")
    path = tmp / "cheap.toml"
    path.write_text(_seed_config(tmp) + ROBUST.format(samples=300, chunk=50))
    return path


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_sample_depends_on_the_seed_and_its_index_only(cheap: Path) -> None:
    study = Study.from_file(cheap)
    forward = [run_sample(study, i)[0] for i in range(6)]
    backward = [run_sample(study, i)[0] for i in reversed(range(6))][::-1]
    assert json.dumps(forward, default=str) == json.dumps(backward, default=str)
    other = Study.from_file(cheap, seed=1)
    assert run_sample(other, 0)[0]["com_height"] != forward[0]["com_height"]
    # the draws follow the declared distributions
    drawn = [study.document(i)[1] for i in range(400)]
    pushes = np.array([d["disturbance[0].impulse"] for d in drawn])
    heights = np.array([d["com_height"] for d in drawn])
    assert 0.0 <= pushes.min() and pushes.max() <= 1.5
    assert abs(np.mean(heights) / 0.15 - 1) < 0.03 and abs(np.std(heights) / 0.015 - 1) < 0.15


def test_serial_and_a_two_worker_local_cluster_write_the_same_file(cheap: Path,
                                                                  tmp_path: Path) -> None:
    study = Study.from_file(cheap, samples=240, chunk=20)
    serial = sweep(study, tmp_path / "serial")
    parallel = sweep(study, tmp_path / "dask", workers=2)
    assert _digest(serial) == _digest(parallel)
    columns = read_samples(serial)
    assert columns["index"].tolist() == list(range(240))
    # and each row is what the sample gives on its own
    for i in (0, 123, 239):
        row, _ = run_sample(study, i)
        assert columns["peak_tilt_deg"][i] == row["peak_tilt_deg"]
        assert bool(columns["survived"][i]) is row["survived"]


def test_a_chunk_on_threads_is_the_serial_chunk_byte_for_byte(tmp_path: Path) -> None:
    """The hobby robot's full stack (sensors, EKF, mapper, safety, motors: the design's blocks
    carry state through a run, and each thread runs its own copies), some robots falling:
    the same Parquet bytes on 1 and on 3 threads, and each row what the sample gives alone."""
    import pyarrow.parquet as pq

    from upright.robust.sweep import run_chunk

    path = tmp_path / "hobby.toml"
    path.write_text(_seed_config(tmp_path, "hobby") + """
[robust]
duration = 1.5
"disturbance[0].impulse" = {dist = "uniform", low = 0.0, high = 1.6}
com_height = {dist = "normal", rel_sigma = 0.1}
""")
    study = Study.from_file(path)
    assert study.nominal().sensed
    files = []
    for threads in (1, 3):
        files.append(tmp_path / f"{threads}.parquet")
        pq.write_table(run_chunk(study, 0, 14, threads), files[-1])
    assert _digest(files[0]) == _digest(files[1])
    columns = read_samples(files[1])
    assert 0 < columns["survived"].sum() < 14  # the pushes range from nothing to a fall
    for i in (0, 7, 13):
        assert columns["peak_tilt_deg"][i] == run_sample(study, i)[0]["peak_tilt_deg"]


def test_a_killed_sweep_resumes_and_ends_with_the_same_file(cheap: Path, tmp_path: Path) -> None:
    command = [sys.executable, "-m", "upright", "robust", str(cheap), "--samples", "240",
               "--chunk", "10", "--json"]
    whole = tmp_path / "whole"
    subprocess.run([*command, "--out", str(whole)], check=True, capture_output=True)
    killed = tmp_path / "killed"
    job = subprocess.Popen([*command, "--out", str(killed)], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(list((killed / "parts").glob("*.parquet"))) < 5:
        assert time.monotonic() < deadline and job.poll() is None
        time.sleep(0.05)
    os.kill(job.pid, signal.SIGKILL)
    job.wait()
    done = len(list((killed / "parts").glob("*.parquet")))
    assert 5 <= done < 24 and not (killed / "samples.parquet").exists()
    resumed = subprocess.run([*command, "--out", str(killed)], check=True, capture_output=True,
                             text=True)
    timing = json.loads(resumed.stdout)["summary"]["timing"]
    assert timing["resumed_with"] >= 10 * done and timing["samples_run"] == 240 - timing[
        "resumed_with"]
    assert _digest(whole / "samples.parquet") == _digest(killed / "samples.parquet")


def test_damaged_parts_are_run_again_on_resume(cheap: Path, tmp_path: Path) -> None:
    """Regression: one damaged part (truncated, empty) made every resume an internal error.
    Parts are checked on resume (footer, rows, study) and the bad ones run again: the same
    file as a sweep never damaged."""
    study = Study.from_file(cheap, samples=40, chunk=10)
    whole = sweep(study, tmp_path / "whole")
    out = tmp_path / "damaged"
    sweep(study, out)
    parts = sorted((out / "parts").glob("*.parquet"))
    parts[0].write_bytes(parts[0].read_bytes()[:100])  # truncated
    parts[1].write_bytes(b"")  # empty
    (out / "samples.parquet").unlink()
    assert _digest(sweep(study, out)) == _digest(whole)


def test_a_sweep_of_another_study_is_not_resumed(cheap: Path, tmp_path: Path) -> None:
    study = Study.from_file(cheap, samples=20, chunk=10)
    sweep(study, tmp_path / "out")
    with pytest.raises(ConfigError, match="another study"):
        sweep(Study.from_file(cheap, samples=20, chunk=10, seed=7), tmp_path / "out")


def test_the_survival_interval_covers_a_ten_times_larger_run(cheap: Path,
                                                             tmp_path: Path) -> None:
    small = Study.from_file(cheap, samples=200, chunk=100)
    large = Study.from_file(cheap, samples=2000, chunk=500, seed=12345)
    a = summarize(read_samples(sweep(small, tmp_path / "small")), small)
    b = summarize(read_samples(sweep(large, tmp_path / "large")), large)
    assert 0.2 < b["survival"] < 0.8  # a study where the answer is not trivially 0 or 1
    low, high = a["survival_ci95"]
    assert low <= b["survival"] <= high, (a["survival_ci95"], b["survival"])
    # the push is what matters; the position offset does not
    ranks = {r["parameter"]: r for r in b["sensitivity"]}
    assert b["sensitivity"][0]["parameter"] == "disturbance[0].impulse"
    assert ranks["disturbance[0].impulse"]["rho_survival"] < -0.5
    assert abs(ranks["x0[0]"]["rho_survival"]) < 0.1
    # the worst samples are falls
    fell = set(np.flatnonzero(~read_samples(tmp_path / "large" / "samples.parquet")["survived"]))
    assert set(b["worst"]) <= fell


def test_the_wilson_interval() -> None:
    low, high = wilson(50, 100)
    assert low == pytest.approx(0.4038, abs=1e-4) and high == pytest.approx(0.5962, abs=1e-4)
    assert wilson(10, 10)[1] == 1.0 and wilson(0, 10)[0] == 0.0
    # its coverage: 95% within a few percent, on binomial draws of a known p
    rng = np.random.default_rng(1)
    hits = [lo <= 0.9 <= hi for lo, hi in
            (wilson(int(k), 200) for k in rng.binomial(200, 0.9, 4000))]
    assert 0.93 < np.mean(hits) < 0.97


def test_the_largest_push_survives_and_a_little_more_falls(cheap: Path) -> None:
    study = Study.from_file(cheap)
    largest = maps.largest_push(study, rel_tol=0.002)
    key = maps.push_key(study)
    seed = int(np.random.default_rng([study.settings.seed, 2**31]).integers(2**63 - 1))
    assert maps._survives(study, {key: largest}, seed)["survived"]
    assert not maps._survives(study, {key: largest * 1.01}, seed)["survived"]
    # a taller robot (slower to fall) survives a larger push under the same design
    assert maps.largest_push(study, {"com_height": 0.2}) > largest
    # robots on threads: each one's push is its own bisection's
    drawn = [{"com_height": h} for h in (0.12, 0.15, 0.2, 0.25)]
    counted: list[int] = []
    on_three = maps.largest_pushes(study, drawn, counted.append, threads=3)
    assert on_three == [maps.largest_push(study, d) for d in drawn] and len(counted) == 4


def test_a_map_on_threads_is_the_map_on_one(tmp_path: Path) -> None:
    """The hobby robot's full stack (its blocks carry state; each thread runs its own): the
    region of attraction's cells on one thread and on three are the same, bit for bit, and
    every cell is counted once."""
    path = tmp_path / "hobby.toml"
    path.write_text(_seed_config(tmp_path, "hobby") + """
[robust]
duration = 1.0
com_height = {dist = "normal", rel_sigma = 0.1}
""")
    study = Study.from_file(path)
    fixed = {"disturbance[0].impulse": 0.0, "scenario.x0[0]": 0.0, "scenario.x0[1]": 0.0}
    thetas, rates = np.radians(np.linspace(-30, 30, 4)), np.radians(np.linspace(-150, 150, 3))
    counted: list[int] = []
    grids = [maps._grid(study, "scenario.x0[2]", thetas, "scenario.x0[3]", rates, fixed, 7,
                        progress=counted.append, threads=threads) for threads in (1, 3)]
    assert len(counted) == 2 * 12
    np.testing.assert_array_equal(grids[0].peak_tilt_deg, grids[1].peak_tilt_deg)
    np.testing.assert_array_equal(grids[0].survived, grids[1].survived)
    assert 0 < grids[0].survived.sum() < 12  # some cells recover, some fall


def test_the_region_of_attraction_holds_upright_and_not_its_corners(cheap: Path) -> None:
    study = Study.from_file(cheap)
    grid = maps.region_of_attraction(study, theta_deg=60, rate_deg=400, points=7)
    assert grid.survived[3, 3] == 1.0  # from upright at rest
    assert grid.survived[0, 0] == 0.0 and grid.survived[-1, -1] == 0.0  # falling, and faster
    # symmetric: the robot is
    assert np.array_equal(grid.survived, grid.survived[::-1, ::-1])


def test_a_two_key_map_gets_worse_with_the_push(cheap: Path) -> None:
    study = Study.from_file(cheap)
    grid = maps.parameter_map(study, "disturbance[0].impulse", (0.0, 3.0), "com_height",
                              (0.12, 0.18), points=5)
    assert grid.survived[:, 0].all() and not grid.survived[:, -1].any()
    assert np.all(np.diff(grid.survived, axis=1) <= 0)  # more push never helps


def test_the_full_stack_sample_runs_the_estimator_and_the_motors(tmp_path: Path) -> None:
    text = _seed_config(tmp_path, "hobby").replace("time = 0.5 ", "time = 1.0 ")
    path = tmp_path / "hobby.toml"
    path.write_text(text + """
[robust]
samples = 4
duration = 2.0
"battery.voltage" = {dist = "uniform", low = 10.0, high = 12.6}
"imu.gyro_noise_density" = {dist = "uniform", low = 0.0001, high = 0.001}
""")
    study = Study.from_file(path)
    row, result = run_sample(study, 0, record=True)
    assert result is not None and result.meta["engine"] == "compiled"
    assert result.y.shape[-1] == 4 and result.meta["input"] == "duty"  # sensed, through PWM
    assert row["survived"] and 10.0 <= row["battery.voltage"] <= 12.6
    assert not np.array_equal(result.x_hat, result.x[:-1])  # the estimate is not the truth


@pytest.mark.parametrize(("table", "expected"), [
    ('mass = {dist = "normal", rel_sigma = 0.1}', "robust.mass: no such key"),
    ('com_height = {dist = "normal"}', "robust.com_height: a normal distribution takes"),
    ('com_height = {dist = "uniform", low = 2, high = 1}', "expected low <= high"),
    ('com_height = {dist = "gamma", rel_sigma = 0.1}', "robust.com_height.dist"),
    ('"robot.nothing" = {dist = "normal", sigma = 1}', r"\[robot\] has no such key"),
    ("samples = 0", "robust.samples = 0: expected an integer from 1 to 100,000,000"),
])
def test_a_bad_robust_table_is_one_line_naming_the_key(
        tmp_path: Path, table: str, expected: str, capsys: pytest.CaptureFixture[str]) -> None:
    from upright.app.cli import main

    path = tmp_path / "bad.toml"
    path.write_text(_seed_config(tmp_path) + "\n[robust]\n" + table + "\n")
    code = main(["robust", str(path), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("upright: error:")
    import re
    assert re.search(expected, lines[0]), lines[0]


def test_the_cli_summary_the_replay_and_the_maps(cheap: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from upright.app.cli import main

    def robust(*args: str) -> dict:  # type: ignore[type-arg]
        assert main(["robust", str(cheap), "--json", "--out", str(out), *args]) == 0
        return json.loads(capsys.readouterr().out)  # type: ignore[no-any-return]

    out = tmp_path / "mc"
    summary = robust("--samples", "60")["summary"]
    assert summary["valid"] == 60 and 0 < summary["survived"] < 60
    assert (out / "robust.png").stat().st_size > 10_000
    worst = summary["worst"][0]
    assert (out / "worst" / f"sample-{worst}.npz").exists()
    row = robust("--replay", str(worst))["sample"]
    columns = read_samples(out / "samples.parquet")
    assert row["peak_tilt_deg"] == columns["peak_tilt_deg"][worst]
    cells = robust("--map", "grid", "--x", "disturbance[0].impulse=0:3", "--y",
                   "com_height=0.12:0.18", "--points", "3")
    assert len(cells["survived"]) == 3 and (out / "grid.png").exists()
    assert math.isclose(cells["x"][-1], 3.0)


def test_a_sample_that_raises_is_kept_and_the_sweep_ends_with_exit_3(
        cheap: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """A bug in one sample's run does not end a sweep: the row says so, the others' results
    are written, and the command ends with exit 3 and one line naming the sample."""
    from upright.app.cli import main
    from upright.sim.simulate import Scenario

    real = Scenario.simulate

    def flaky(self, robot, controller, **kwargs):  # type: ignore[no-untyped-def]
        if kwargs.get("label") == "sample 7":
            raise ZeroDivisionError("division by zero")
        return real(self, robot, controller, **kwargs)

    monkeypatch.setattr(Scenario, "simulate", flaky)
    code = main(["robust", str(cheap), "--samples", "20", "--out", str(tmp_path / "o"),
                 "--json"])
    out, err = capsys.readouterr()
    assert code == 3
    [line] = err.strip().splitlines()
    assert line.startswith("upright: internal error: 1 samples raised (the first, sample 7: "
                           "error: ZeroDivisionError")
    summary = json.loads(out)["summary"]
    assert summary["errors"] == [7] and summary["valid"] == 19
    columns = read_samples(tmp_path / "o" / "samples.parquet")
    assert columns["status"][7].startswith("error: ZeroDivisionError")


def test_check_resolves_the_robust_tables_keys(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    from upright.app.cli import main

    path = tmp_path / "robot.toml"
    path.write_text(_seed_config(tmp_path) + '\n[robust]\nmass = {dist = "normal", '
                    'rel_sigma = 0.1}\n')
    assert main(["check", str(path)]) == 2
    [line] = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"upright: error: {path}: robust.mass: no such key in the tables "
                           "the file writes (actuator, ")
    assert "robot, " in line and line.endswith("disturbance[0].impulse or x0[2]")


def test_a_signalled_cluster_sweep_leaves_no_process_behind(cheap: Path, tmp_path: Path) -> None:
    """Regression: SIGTERM to `upright robust --workers 2` killed the command and left its
    cluster's workers in its process group. Now it ends as Ctrl-C does: the cluster closed, the
    parts kept for a resume, exit 143, nothing of its group left running."""
    out = tmp_path / "out"
    job = subprocess.Popen([sys.executable, "-m", "upright", "robust", str(cheap), "--samples",
                            "4000", "--chunk", "20", "--workers", "2", "--out", str(out)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           start_new_session=True)
    deadline = time.monotonic() + 120
    while not (out / "parts").is_dir() or not any((out / "parts").glob("*.parquet")):
        assert time.monotonic() < deadline and job.poll() is None
        time.sleep(0.05)
    job.send_signal(signal.SIGTERM)
    _, err = job.communicate(timeout=120)
    assert job.returncode == 128 + signal.SIGTERM, err.decode()
    deadline = time.monotonic() + 20
    while True:  # a child that exits is reaped by init within moments
        ps = subprocess.run(["ps", "-eo", "pgid,stat"], capture_output=True, text=True).stdout
        left = [line for line in ps.splitlines()[1:]
                if line.split()[0] == str(job.pid) and not line.split()[1].startswith("Z")]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    try:
        assert left == []
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(job.pid, signal.SIGKILL)
    assert any((out / "parts").glob("*.parquet"))


@pytest.mark.parametrize(("extra", "says"), [
    (["--map", "roa", "--points", "0"], r"--points 0: expected an integer from 2 to 101"),
    (["--map", "roa", "--points", "-2"], r"--points -2: expected an integer from 2 to 101"),
    (["--map", "grid", "--x", "com_height=0.1:0.2", "--y", "com_height=0.1:0.2",
      "--points", "100000"], r"--points 100000: expected"),
    (["--out", "AFILE"], r"--out .*afile: is a file; expected a folder"),
    (["--scheduler", "bogus::addr"], r"--scheduler bogus::addr: not a scheduler's address"),
    (["--threads", "0"], r"--threads 0: expected an integer from 1 to"),
    (["--threads", "2", "--workers", "2"], r"--threads 2: runs samples in this process"),
], ids=["points-0", "points-negative", "points-huge", "out-a-file", "scheduler-malformed",
        "threads-0", "threads-and-workers"])
def test_robust_options_a_user_gets_wrong_are_one_line_exit_2(
        cheap: Path, tmp_path: Path, extra: list[str], says: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 24: each was an exit 3 (matplotlib's shape error for 0 points, numpy's for -2,
    a 74.5 GiB MemoryError for 100,000; FileExistsError; distributed's ValueError)."""
    import re

    from upright.app.cli import main

    (tmp_path / "afile").write_text("mine")
    extra = [str(tmp_path / "afile") if e == "AFILE" else e for e in extra]
    code = main(["robust", str(cheap), "--samples", "4", "--out", str(tmp_path / "o"), *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and re.search(says, err), err
    assert (tmp_path / "afile").read_text() == "mine"
    with pytest.raises(ParameterError, match="points"):
        maps.region_of_attraction(Study.from_file(cheap), points=1)


def test_a_write_the_disk_refuses_is_exit_2_naming_the_file(cheap: Path, tmp_path: Path) -> None:
    """A file-size limit (EFBIG, as a full disk or a FAT card's 4 GB gives): one line, exit 2,
    the file named (a write failure was an internal error)."""
    import resource
    import signal
    import subprocess
    import sys

    def limited() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write fails instead of the process
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    done = subprocess.run([sys.executable, "-m", "upright_cli", "robust", str(cheap),
                           "--samples", "10", "--out", str(tmp_path / "o")],
                          preexec_fn=limited, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "cannot write" in done.stderr
    assert "File too large" in done.stderr and "internal error" not in done.stderr


def test_a_kalman_filter_builds_after_a_monte_carlo_in_the_same_process(tmp_path: Path
                                                                        ) -> None:
    """Found by the issue-24 fuzzer: after `upright robust` ran in a process, building a
    Kalman filter there raised numba's "NRT_adapt_ndarray_to_python: 'descr' is NULL" (an exit
    3 for a later command, a RuntimeError in a notebook): the model's functions, loaded from
    the cache first as a compiled engine's callees, could not return arrays to Python. A fresh
    process, as a notebook is: the Monte Carlo first, then the filter."""
    import subprocess
    import sys

    sensed = tmp_path / "sensed.toml"  # the full stack: the EKF runs inside the engine
    sensed.write_text('[robot]\n\n[scenario]\nduration = 1.0\n\n[[disturbance]]\nkind = "push"\n'
                      "time = 0.5\nimpulse = 0.2\n\n[robust]\n"
                      'com_height = {dist = "normal", rel_sigma = 0.05}\n')
    script = (
        "from upright.config import load_config\n"
        "config = load_config(None)\n"
        "suite = config.sensors(default=True)\n"
        "from upright.app.cli import main\n"
        f"assert main(['robust', {str(sensed)!r}, '--samples', '3', '--replay', '1', "
        f"'--out', {str(tmp_path / 'replayed')!r}, '--json']) == 0\n"
        "config.estimator('kalman', suite, 200.0)\n"
        "print('built')\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0 and done.stdout.strip().endswith("built"), done.stderr[-600:]


@pytest.mark.parametrize("robot", ["seed", "hobby"])
def test_the_configs_init_writes_run_robust_as_written(robot: str, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    """Issue 25: `upright robust` refused both init configs (its default 5 s ended at their
    5 s push) while check said ok. Now [robust]'s duration is the scenario's, and the init
    configs carry a [robust] table of what a builder measures by hand (the centre of mass
    ±10%, the masses ±3%, the motors' constant ±10%, the pack's charge)."""
    from upright.app.cli import main

    path = tmp_path / f"{robot}.toml"
    assert main(["init", "--robot", robot, str(path)]) == 0
    assert main(["check", str(path)]) == 0
    capsys.readouterr()
    assert main(["robust", str(path), "--samples", "6", "--out", str(tmp_path / "mc"),
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["summary"]
    study = Study.from_file(path)
    assert result["samples"] == 6 and result["invalid"] == 0 and result["errors"] == []
    assert study.settings.duration == 10.0 and len(study.parameters) >= 3


def test_an_empty_study_and_a_missing_extra_are_refused_before_anything_is_made(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 25: a [robust] table with no keys varied nothing and reported "200 of 200:
    100.0%"; without pyarrow (the README's plain install) robust was an exit 3 ("No module
    named 'pyarrow'") and left a half-made folder."""
    from upright.app.cli import main

    from .conftest import without

    empty = tmp_path / "empty.toml"
    empty.write_text(_seed_config(tmp_path) + "\n[robust]\nsamples = 5\n")
    for argv in (["check", str(empty)], ["robust", str(empty), "--out", str(tmp_path / "a")]):
        assert main(argv) == 2
        assert "no uncertain parameter" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()
    study = tmp_path / "study.toml"
    study.write_text(_seed_config(tmp_path) + ROBUST.format(samples=4, chunk=2))
    out = tmp_path / "b"
    done = without("pyarrow", ["robust", str(study), "--out", str(out)])
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "pip install 'upright[cluster]'" in done.stderr
    assert not out.exists()


def test_a_study_of_only_invalid_robots_fails_saying_so_and_the_push_map_names_its_table(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 25: a study whose every draw was an invalid robot printed "survived 0 of 0:
    nan%" and exited 0; `--map push` printed "over 200 robots of : …" (rich took [robust] for
    markup)."""
    from upright.app.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text(_seed_config(tmp_path) + '\n[robust]\nsensed = false\nduration = 1.0\n'
                   'body_mass = {dist = "uniform", low = -2.0, high = -1.0}\n')
    assert main(["robust", str(bad), "--samples", "8", "--seed", "1",
                 "--out", str(tmp_path / "a")]) == 1
    err = capsys.readouterr().err
    assert "samples drew a robot that is not valid" in err
    study = tmp_path / "push.toml"
    study.write_text(_seed_config(tmp_path) + ROBUST.format(samples=2, chunk=2))
    assert main(["robust", str(study), "--map", "push", "--out", str(tmp_path / "p")]) == 0
    assert "2 robots of [robust]:" in " ".join(capsys.readouterr().out.split())


def test_a_map_reports_its_progress_cell_by_cell(cheap: Path) -> None:
    """Issue 25: `robust --map push` ran 61 s on a blank screen; the maps now call back after
    each cell (the command draws a bar on a terminal), and the map is the same with it."""
    study = Study.from_file(cheap)
    calls: list[int] = []
    with_bar = maps.region_of_attraction(study, points=3, progress=calls.append)
    assert calls == [1] * 9
    np.testing.assert_array_equal(with_bar.survived,
                                  maps.region_of_attraction(study, points=3).survived)


def test_commands_close_the_figures_they_make(cheap: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    """Found in issue 24's last full run: robust's and identify's figures were never closed, so
    a process that ran 20 commands (a notebook, a test worker) got matplotlib's "more than 20
    figures" warning, an exit 3 under warnings-as-errors. After each command none is open."""
    import matplotlib.pyplot as plt

    from upright.app.cli import main

    from .test_hostile_files import imu_log

    plt.close("all")
    log = imu_log(tmp_path / "still.csv")
    for argv in (["robust", str(cheap), "--samples", "4", "--out", str(tmp_path / "mc")],
                 ["robust", str(cheap), "--map", "roa", "--points", "2",
                  "--out", str(tmp_path / "roa")],
                 ["identify", "imu", str(log)],
                 ["identify", "imu", str(log), "--plot", str(tmp_path / "allan.png")]):
        assert main(argv) == 0, capsys.readouterr().err
        assert plt.get_fignums() == [], argv


def test_the_default_threads_are_the_cores_at_most_four(monkeypatch: pytest.MonkeyPatch) -> None:
    """A sample's set-up holds Python's lock (a fifth of it), so more threads than about five
    add nothing: the default takes the cores this process may use, at most 4."""
    import os

    from upright.robust.monte_carlo import MAX_DEFAULT_THREADS, default_threads

    for cores, expected in ((1, 1), (2, 2), (64, MAX_DEFAULT_THREADS)):
        monkeypatch.setattr(os, "sched_getaffinity", lambda _pid, n=cores: set(range(n)))
        assert default_threads() == expected
    assert MAX_DEFAULT_THREADS == 4
