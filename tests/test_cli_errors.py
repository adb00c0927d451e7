"""Every sub-command's error paths: exit 2 and one clear line, no traceback; `check` lists every
problem at once; `--json` on every command that has a result; `-v` says more on stderr only."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from upright.app.cli import main

CONFIG_COMMANDS = ["design", "simulate", "compare", "demo", "check"]
BAD_FILES = {
    "missing": (None, "no such file"),
    "bad_toml": ("[robot\nbase_mass = 1\n", "not valid TOML"),
    "bad_value": ("[robot]\nbase_mass = -0.5\n", "robot.base_mass = -0.5: expected a finite "
                                                  "number > 0 (kg)"),
    "unknown_key": ("[robot]\nbase_mas = 0.5\n", "unknown key 'robot.base_mas'"),
    "wrong_type": ("[scenario]\nrate = \"fast\"\n", "scenario.rate = 'fast': expected a number"),
}


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("command", CONFIG_COMMANDS)
@pytest.mark.parametrize("case", BAD_FILES)
def test_every_config_command_refuses_a_bad_file_in_one_line(
        command: str, case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text, expected = BAD_FILES[case]
    path = tmp_path / "robot.toml"
    if text is not None:
        path.write_text(text)
    extra = ["--out", str(tmp_path / "out")] if command in ("simulate", "compare", "demo") else []
    code, out, err = run(capsys, command, str(path), *extra)
    assert code == 2
    assert out == ""
    line = one_line(err)
    assert line.startswith(f"upright: error: {path}: ")
    assert expected in line
    assert not (tmp_path / "out").exists()  # refused before anything was written


@pytest.mark.parametrize("command", ["simulate", "compare", "demo"])
def test_an_output_folder_that_cannot_be_written_exits_2(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    code, out, err = run(capsys, command, "--out", str(blocker / "out"))
    assert code == 2 and out == ""
    assert str(blocker / "out") in one_line(err)


def test_init_refuses_an_existing_file_and_an_unwritable_place(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "robot.toml"
    target.write_text("# mine\n")
    code, _, err = run(capsys, "init", str(target))
    assert code == 2 and "exists already (use --force to overwrite)" in one_line(err)
    assert target.read_text() == "# mine\n"
    code, _, err = run(capsys, "init", str(tmp_path / "no" / "such" / "robot.toml"))
    assert code == 2 and "cannot write" in one_line(err)
    with pytest.raises(SystemExit) as caught:  # argparse's usage errors: exit 2, one line
        main(["init", "--robot", "tank", str(tmp_path / "x.toml")])
    assert caught.value.code == 2 and "invalid choice: 'tank'" in one_line(capsys.readouterr().err)


def test_animate_error_paths(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "animate", str(tmp_path / "missing.npz"))
    assert code == 2 and "missing.npz" in one_line(err)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    code, _, err = run(capsys, "animate", str(junk))
    assert code == 2 and "junk.npz" in one_line(err)
    assert run(capsys, "simulate", "--out", str(tmp_path / "r"))[0] == 0
    saved = str(tmp_path / "r" / "run.npz")
    code, _, err = run(capsys, "animate", saved, "--fps", "0")
    assert code == 2 and "--fps 0.0: expected a number of frames per second > 0" in one_line(err)
    code, _, err = run(capsys, "animate", saved, "--out", str(tmp_path / "run.avi"))
    assert code == 2 and "expected a file ending in .gif or .mp4" in one_line(err)
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for suffix in (".gif", ".mp4"):
        code, _, err = run(capsys, "animate", saved, "--fps", "2",
                           "--out", str(blocker / f"run{suffix}"))
        assert code == 2 and "cannot write" in one_line(err), suffix


def test_check_reports_every_problem_at_once_with_its_path(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('[robot]\nbase_mass = -1.0\ncolour = "red"\ncom_height = "tall"\n\n'
                    "[pid]\nkp = -3.0\n\n[scenario]\nrate = 0.0\nx0 = [0, 0, 0.1]\n\n"
                    '[[disturbance]]\nkind = "push"\ntime = 50.0\nimpulse = 0.2\n')
    code, out, err = run(capsys, "check", str(path))
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    expected = ["robot.com_height = 'tall': expected a number", "unknown key 'robot.colour'",
                "robot.base_mass = -1.0: expected a finite number > 0",
                "scenario.x0 = [0.0, 0.0, 0.1]: expected 4 numbers",
                "scenario.rate = 0.0: expected a finite number > 0",
                "disturbance[0].time = 50.0: expected a time before the end",
                "pid.kp = -3.0: expected a finite number >= 0"]
    assert len(lines) == len(expected)
    for line, text in zip(lines, expected, strict=True):
        assert line.startswith(f"upright: error: {path}: ") and text in line
    code, out, _ = run(capsys, "check", str(path), "--json")
    report = json.loads(out)
    assert code == 2 and report["ok"] is False and len(report["problems"]) == len(expected)
    # the other commands say the first problem and how many more, on one line
    code, _, err = run(capsys, "design", str(path))
    assert code == 2 and one_line(err).endswith(f"(and {len(expected) - 1} more problems)")


def test_json_on_init_check_and_animate(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "robot.toml"
    code, out, _ = run(capsys, "init", str(path), "--json")
    assert code == 0 and json.loads(out) == {"file": str(path), "robot": "seed"}
    code, out, _ = run(capsys, "check", str(path), "--json")
    assert code == 0 and json.loads(out) == {"file": str(path), "ok": True, "problems": [],
                                             "warnings": []}
    code, out, _ = run(capsys, "simulate", str(path), "--json", "--out", str(tmp_path / "r"))
    assert code == 0 and json.loads(out)["status"] == "completed"
    code, out, _ = run(capsys, "animate", str(tmp_path / "r" / "run.npz"), "--fps", "3",
                       "--json")
    assert code == 0 and json.loads(out)["frames"] == 30


def test_verbose_adds_detail_on_stderr_and_quiet_is_the_default(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "simulate", "--json", "--out", str(tmp_path / "q"))
    assert code == 0 and err == ""
    code, out_v, err_v = run(capsys, "simulate", "-v", "--json", "--out", str(tmp_path / "v"))
    assert code == 0
    assert json.loads(out_v)["metrics"] == json.loads(out)["metrics"]  # stdout stays the result
    assert "Robot, 200 Hz, 10 s, 1 disturbance(s)" in err_v
    assert "lqr: ran the full 10 s" in err_v or "lqr: " in err_v


def test_compare_saves_every_run_and_animates_them_side_by_side(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from PIL import Image

    config = tmp_path / "short.toml"
    config.write_text("[scenario]\nduration = 1.0\n\n[[disturbance]]\nkind = \"push\"\n"
                      "time = 0.5\nimpulse = 0.2\n")
    out = tmp_path / "cmp"
    code, stdout, _ = run(capsys, "compare", str(config), "--animate", "--json", "--out", str(out))
    assert code == 0
    files = json.loads(stdout)["files"]
    for name in ("lqr", "pid", "cascade", "place"):
        assert str(out / f"{name}.npz") in files
    with Image.open(out / "compare.gif") as image:
        assert image.n_frames == 25  # 1 s × 25 fps
        assert image.size == (4 * 320, 272)  # four panels of 4 in × 80 dpi
    code, stdout, _ = run(capsys, "animate", str(out / "lqr.npz"), str(out / "pid.npz"),
                          "--out", str(tmp_path / "two.mp4"), "--json")
    assert code == 0 and json.loads(stdout)["frames"] == 25
    assert (tmp_path / "two.mp4").read_bytes()[4:8] == b"ftyp"


def test_json_never_holds_nan_or_infinity(tmp_path, monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    """A cost that overflowed, an undefined time: null in --json and in metrics.json, read by
    a parser that refuses NaN and Infinity (the run's status and reason are beside them)."""
    import json

    import numpy as np

    import upright.app.cli as cli
    import upright.app.commands.simulate as simulate_command
    from upright._json import dumps
    from upright.sim.metrics import metrics as real

    class Overflowed:
        def __init__(self, run, Q, R):  # type: ignore[no-untyped-def]
            self.values = {**real(run, Q, R).as_dict(), "cost": float("inf"),
                           "settling_time": float("nan"), "peak_tilt": np.float64("-inf")}

        def as_dict(self):  # type: ignore[no-untyped-def]
            return self.values

    def strict(text: str) -> object:
        def refuse(constant: str) -> object:
            raise AssertionError(f"{constant} in JSON")
        return json.loads(text, parse_constant=refuse)

    monkeypatch.setattr(simulate_command, "metrics", Overflowed)
    assert cli.main(["simulate", "--out", str(tmp_path), "--json"]) == 0
    printed = strict(capsys.readouterr().out)
    written = strict((tmp_path / "metrics.json").read_text())
    for values in (printed["metrics"], written):  # type: ignore[index]
        assert values["cost"] is None and values["settling_time"] is None
        assert values["peak_tilt"] is None and values["fell"] is False
    assert dumps({"a": [np.float32(1.5), np.array([np.nan, 2.0])]}) == '{"a": [1.5, [null, 2.0]]}'


WORK = {  # what a config asks for, bounded: check refuses it first, and so does every command
    "ticks": ("[scenario]\nduration = 1e6\n", "scenario.duration = '200000000 ticks at 200 Hz': "
              "expected at most 10,000,000 ticks"),
    "rate": ("[scenario]\nrate = 1e7\nduration = 1.0\n", "scenario.rate = 10000000.0: "
             "expected at most 100000 Hz"),
    "substeps": ("[scenario]\nsubsteps = 1000000\n", "scenario.substeps = 1000000: expected "
                 "at most 10000"),
    "steps": ("[scenario]\nsubsteps = 9000\nduration = 100.0\n", "scenario.substeps = 9000: "
              "expected at most 100,000,000 physics steps in all"),
    "delay": ("[scenario]\ndelay_ticks = 1000000000\n", "scenario.delay_ticks = 1000000000: "
              "expected fewer ticks than the run has (2000)"),
    "seed": ("[scenario]\nseed = -1\n", "scenario.seed = -1: expected an integer from 0"),
    "block_rows": ("[runtime]\nblock_rows = 1000000000\n", "runtime.block_rows = 1000000000: "
                   "expected an integer from 1 to 100000"),
}


@pytest.mark.parametrize("command", ["check", "simulate", "run"])  # demo and export load the
@pytest.mark.parametrize("case", WORK)  # config the same way (tests/test_fuzz.py runs export)
def test_work_beyond_the_limits_is_refused_up_front_naming_the_key(
        command: str, case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text, expected = WORK[case]
    path = tmp_path / "robot.toml"
    path.write_text(text)
    extra = {"simulate": ["--out", str(tmp_path / "out")], "demo": ["--out", str(tmp_path / "out")],
             "run": ["--sim", "--virtual", "--log", str(tmp_path / "r.uplog")],
             "export": ["--target", "json", "--out", str(tmp_path / "out")]}.get(command, [])
    started = __import__("time").perf_counter()
    code, _, err = run(capsys, command, str(path), *extra)
    assert code == 2 and expected in one_line(err)
    assert __import__("time").perf_counter() - started < 30  # refused, not attempted
    assert not (tmp_path / "out").exists() and not (tmp_path / "r.uplog").exists()


@pytest.mark.parametrize(("fps", "expected"), [
    ("1e6", "--fps 1000000.0: expected a number of frames per second > 0 and <= 100"),
    ("inf", "--fps inf: expected"), ("nan", "--fps nan: expected"), ("0", "--fps 0.0: expected"),
])
def test_animate_refuses_a_frame_rate_it_cannot_make(fps: str, expected: str, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    code, _, err = run(capsys, "animate", str(tmp_path / "run.npz"), "--fps", fps, "--out",
                       str(tmp_path / "a.gif"))
    assert code == 2 and expected in one_line(err)
    assert not (tmp_path / "a.gif").exists()


def test_a_short_scenario_is_not_failed_by_the_default_push_it_never_wrote(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The default push comes at 5 s: a 2 s scenario without [[disturbance]] runs without it;
    a push the user wrote after the end is still an error."""
    path = tmp_path / "short.toml"
    path.write_text("[scenario]\nduration = 2.0\n")
    code, out, _ = run(capsys, "simulate", str(path), "--out", str(tmp_path / "o"), "--json")
    assert code == 0 and json.loads(out)["status"] == "completed"
    from upright.config import load_config

    assert load_config(path).scenario.disturbances == ()
    assert len(load_config(None).scenario.disturbances) == 1  # 10 s: the default push
    path.write_text("[scenario]\nduration = 2.0\n[[disturbance]]\nkind = \"push\"\ntime = 5.0\n"
                    "impulse = 0.5\n")
    code, _, err = run(capsys, "check", str(path))
    assert code == 2 and "disturbance[0].time = 5.0: expected a time before the end" in \
        one_line(err)


def _log_with(path: Path, header: bytes) -> Path:
    import struct

    from upright.runtime.telemetry import MAGIC

    path.write_bytes(MAGIC + struct.pack("<I", len(header)) + header)
    return path


@pytest.mark.parametrize("make", [
    lambda d: (d / "empty.npz", b""),
    lambda d: (d / "empty.uplog", b""),
    lambda d: (d / "text.npz", b"[robot]\nbase_mass = 1\n"),
])
@pytest.mark.parametrize("command", ["plot", "animate"])
def test_damaged_inputs_are_one_line_and_exit_2(make: Any, command: str, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    path, content = make(tmp_path)
    path.write_bytes(content)
    code, _, err = run(capsys, command, str(path), "--out", str(tmp_path / "o.gif"))
    assert code == 2 and f"{path}: not an upright run file" in one_line(err)


@pytest.mark.parametrize(("header", "expected"), [
    (b"{}", "the log's header is damaged (no columns or rate)"),
    (b'{"columns": ["t"], "rate": -1}', "the log's header is damaged"),
    (b"\xff\xfe", "the log's header is damaged"),
    (b"[" * 100000 + b"]" * 100000, "the log's header is damaged"),
])
def test_a_log_with_a_damaged_header_is_one_line(header: bytes, expected: str, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    path = _log_with(tmp_path / "bad.uplog", header)
    for command in ("plot", "animate"):
        code, _, err = run(capsys, command, str(path), "--out", str(tmp_path / "o.gif"))
        assert code == 2 and expected in one_line(err)


def test_a_log_without_ticks_is_one_line(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    from upright.runtime import TelemetryLog

    path = tmp_path / "none.uplog"
    with TelemetryLog(path, ["t", "x_hat[0]"], {"rate": 200.0}) as log:
        log.event({"kind": "end", "status": "stopped", "reason": "stopped at once"})
    for command in ("plot", "animate"):
        code, _, err = run(capsys, command, str(path), "--out", str(tmp_path / "o.gif"))
        assert code == 2 and "holds no ticks" in one_line(err)


@pytest.mark.parametrize(("text", "expected"), [
    ("[robot]\ncom_height = 1e200\n", "robot.com_height = 1e+200: expected a real robot's SI "
                                      "value, at most 1e+100"),
    ("[robot]\npivot_friction = 1e300\n", "robot.pivot_friction = 1e+300: expected a real "
                                          "robot's SI value, at most 1e+100"),
    ("[robot]\npivot_friction = 1e99\n", "robot: the linearised model has entries up to 1.07e+101"),
    ("a = " + "[" * 3000 + "]" * 3000 + "\n", "nested too deeply"),
    ("[cascade]\nmax_tilt_deg = -3\n", "cascade.max_tilt_deg = -3.0: expected a finite number "
                                       "of degrees > 0"),
    ("[sensors.imu]\nheight = -1\n", "sensors.imu.height = -1.0: expected"),
    ("[pid]\noutput_limit = -2\n", "pid.output_limit = -2.0: expected a number > 0"),
])
@pytest.mark.parametrize("command", ["check", "simulate"])
def test_absurd_values_name_what_the_user_wrote(text: str, expected: str, command: str,
                                                tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(text)
    extra = ["--out", str(tmp_path / "o")] if command == "simulate" else []
    code, _, err = run(capsys, command, str(path), *extra)
    assert code == 2 and expected in one_line(err)


def test_plot_refuses_a_file_it_cannot_draw(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    code, _, err = run(capsys, "plot", str(tmp_path / "run.npz"), "--out", str(tmp_path / "x.txt"))
    assert code == 2 and "--out " in one_line(err) and "expected a figure file ending in" in err
    assert not (tmp_path / "x.txt").exists()


def test_place_refuses_right_half_plane_poles(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "rhp.toml"
    path.write_text("[place]\npoles = [-1, -2, 0.5, -3]\n")
    for command in ("check", "design"):
        code, _, err = run(capsys, command, str(path))
        assert code == 2 and ("place.poles = [-1.0, -2.0, 0.5, -3.0]: expected poles in the "
                              "left half-plane (real part < 0): a pole at 0.5 makes the loop "
                              "unstable") in one_line(err)


def test_design_warns_when_the_loop_is_too_slow_for_its_poles(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """|λ|·dt of the fastest closed-loop pole: 0.068 for the seed at 200 Hz (no warning);
    a fast design at 20 Hz is warned about, in the table, in --json and on stderr."""
    code, out, err = run(capsys, "design", "--json")
    sampling = json.loads(out)["sampling"]
    assert code == 0 and err == "" and sampling["warning"] is None
    assert sampling["pole_times_dt"] == pytest.approx(13.628 / 200.0, rel=1e-3)
    path = tmp_path / "slow.toml"
    path.write_text("[scenario]\nrate = 20.0\n[lqr]\nR = 0.001\n")
    code, out, err = run(capsys, "design", str(path), "--json")
    sampling = json.loads(out)["sampling"]
    assert code == 0 and sampling["pole_times_dt"] > 0.5
    assert sampling["warning"].startswith("the fastest closed-loop pole")
    assert f"upright: warning: {sampling['warning']}\n" in err
    # and the sampled loops' margins say what the warning fears: they are unstable
    margins = json.loads(out)["margins"]
    assert [row["stable"] for row in margins["loops"]] == [True, False, False]
    assert err.count("the sampled loop is unstable as designed") == 2
    code, out, _ = run(capsys, "design", str(path))
    assert code == 0 and "WARNING: the fastest closed-loop pole" in " ".join(out.split())


def test_compare_says_why_a_run_fell_and_why_tilt_kalman_does(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "compare", "--estimators", "ekf,tilt_kalman", "--out",
                       str(tmp_path))
    text = " ".join(out.split())
    assert code == 0 and "ekf: stayed up (ran the full 10 s)." in text
    assert "tilt_kalman: did not stay up — the body reached the floor" in text
    assert "TiltKalman trusts the accelerometer's angle" in text


def test_run_duration_is_bounded_as_check_bounds_the_scenario(
        capsys: pytest.CaptureFixture[str]) -> None:
    """Regression: `run --duration` bypassed the 10-million-tick bound `check` enforces (a
    1e9 s run planned its arrays and ran)."""
    from upright.app.cli import main

    assert main(["run", "--sim", "--virtual", "--duration", "1e9"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--duration 1e+09: at most 10,000,000 ticks" in err


@pytest.mark.parametrize(("argv", "says"), [
    (["--samples", "1000000000000"], "robust.samples = 1000000000000: expected an integer "
                                     "from 1 to 100,000,000"),
    (["--workers", "100000"], "--workers 100000: expected an integer from 1 to 1024"),
])
def test_robust_work_is_bounded_before_it_starts(argv: list[str], says: str, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """Regression: 1e12 samples spent 4 GB planning before running one; --workers was
    unbounded (100 workers on 2 cores took 5 GB and wrote nothing)."""
    from upright.app.cli import main

    path = tmp_path / "r.toml"
    path.write_text('[scenario]\nduration = 6.0\n[robust]\nduration = 6.0\n'
                    '"robot.com_height" = {dist = "uniform", rel_range = 0.1}\n')
    assert main(["robust", str(path), "--out", str(tmp_path / "out"), *argv]) == 2
    err = capsys.readouterr().err
    assert says in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_simulate_refuses_an_unwritable_folder_before_it_simulates(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The folder is made first: a user is told at once, not after the run (and the compile
    a first run does, whose notes made the refusal more than one line on a cold machine)."""
    from upright.config.setup import DesignConfig

    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("simulated before the folder was refused")

    monkeypatch.setattr(DesignConfig, "run", never)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    code, out, err = run(capsys, "simulate", "--out", str(blocker / "out"))
    assert code == 2 and out == "" and str(blocker / "out") in one_line(err)
