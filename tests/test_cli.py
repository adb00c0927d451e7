"""The ``upright`` command: the seed's numbers in both outputs, and one clear line for bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from upright import Robot, lqr
from upright.app.cli import main

from .conftest import SEED_Q, SEED_R

BAD_CONFIGS = sorted((Path(__file__).parent / "bad_configs").glob("*.toml"))
NO_COMMENT = {"not_utf8.toml": "cannot read"}


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_design_json_has_the_seed_numbers(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "design", "--json")
    assert code == 0 and err == ""
    report = json.loads(out)  # exactly one JSON object
    assert set(report) >= {"robot", "p", "A", "B", "open_loop", "controllability", "lqr"}
    assert report["robot"] == {"base_mass": 0.5, "body_mass": 0.5, "com_height": 0.15,
                               "body_inertia": pytest.approx(0.00375), "gravity": 9.81,
                               "base_friction": 0.0, "pivot_friction": 0.0}
    assert report["p"] == pytest.approx(0.009375, abs=1e-12)
    A, B = np.array(report["A"]), np.array(report["B"])
    assert round(A[1, 2], 3) == 5.886 and round(A[3, 2], 2) == 78.48
    assert B.round(3).ravel().tolist() == [0.0, 1.6, 0.0, 8.0]
    eig = report["open_loop"]["eigenvalues"]
    assert [[round(re, 2), round(im, 2)] for re, im in eig] == [
        [-8.86, 0], [0, 0], [0, 0], [8.86, 0]]
    assert report["open_loop"]["stable"] is False
    assert report["controllability"]["rank"] == 4
    assert report["controllability"]["controllable"] is True
    assert report["controllability"]["condition_number"] > 1
    lq = report["lqr"]
    assert np.round(lq["K"], 2).tolist() == [[-1.00, -2.00, 24.60, 3.07]]
    cl = [[round(re, 2), round(im, 2)] for re, im in lq["closed_loop_eigenvalues"]]
    assert cl == [[-13.63, 0], [-6.07, 0], [-0.84, -0.5], [-0.84, 0.5]]
    assert lq["Q"] == np.diag([1.0, 1.0, 10.0, 1.0]).tolist() and lq["R"] == [[1.0]]
    oracle = lqr(Robot(base_mass=0.5, body_mass=0.5, com_height=0.15).linearize(), SEED_Q, SEED_R)
    np.testing.assert_allclose(lq["K"], oracle.K, rtol=1e-12)
    np.testing.assert_allclose(lq["P"], oracle.P, rtol=1e-12)
    assert lq["cost"] == pytest.approx(0.1**2 * oracle.P[2, 2], rel=1e-12)


def test_design_tables_show_the_seed_numbers(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "design")
    assert code == 0
    for text in ("0.009375", "5.886", "78.48", "1.6", "-8.859", "8.859", "rank [B AB A²B A³B] = 4",
                 "-1 ", "-2.004", "24.6", "3.073", "N·s/rad", "-13.63", "-6.073",
                 "-0.8371", "0.4975i", "x₀ᵀPx₀ = 0.376683", "unstable"):
        assert text in out, text


def test_design_reads_a_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "robot.toml"
    config.write_text("[robot]\nbase_mass = 1.0\nbody_mass = 2.0\ncom_height = 0.3\n"
                      "base_friction = 0.1\n[lqr]\nQ = [[10, 0, 0, 0], [0, 1, 0, 0], "
                      "[0, 0, 100, 0], [0, 0, 0, 1]]\nR = [[0.5]]\n")
    code, out, _ = run(capsys, "design", str(config), "--json")
    assert code == 0
    report = json.loads(out)
    robot = Robot(base_mass=1.0, body_mass=2.0, com_height=0.3, base_friction=0.1)
    oracle = lqr(robot.linearize(), [10, 1, 100, 1], 0.5)
    np.testing.assert_allclose(report["lqr"]["K"], oracle.K, rtol=1e-12)
    assert report["robot"]["body_inertia"] == pytest.approx(2.0 * 0.09 / 3)


@pytest.mark.parametrize("command", ["design", "simulate", "compare"])
@pytest.mark.parametrize("path", BAD_CONFIGS, ids=lambda p: p.name)
def test_bad_config_gives_one_clear_line(path: Path, command: str, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    expected = NO_COMMENT.get(path.name) or path.read_text().splitlines()[0].removeprefix(
        "# expect: ")
    extra = [] if command == "design" else ["--out", str(tmp_path / "out")]
    code, out, err = run(capsys, command, str(path), *extra)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"upright: error: {path}") or "not valid TOML" in lines[0]
    assert expected in lines[0]


def test_a_missing_file_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "design", "missing.toml")
    assert (code, out) == (2, "")
    assert err == "upright: error: missing.toml: no such file\n"


@pytest.mark.parametrize(("argv", "expected"), [
    (["design", "--bogus"], "unrecognized arguments: --bogus"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    ([], "required: COMMAND"),
])
def test_usage_errors_exit_2(argv: list[str], expected: str,
                             capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as caught:
        main(argv)
    _, err = capsys.readouterr()
    assert caught.value.code == 2
    assert len(err.strip().splitlines()) == 1 and expected in err


def test_the_installed_command_runs_without_a_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot]\nbase_mass = -1\n")
    result = subprocess.run([sys.executable, "-m", "upright", "design", str(bad)],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert result.stderr.strip() == (f"upright: error: {bad}: robot.base_mass = -1.0: "
                                     "expected a finite number > 0 (kg)")
    good = subprocess.run([sys.executable, "-m", "upright", "design", "--json"],
                          capture_output=True, text=True, check=True)
    assert json.loads(good.stdout)["p"] == pytest.approx(0.009375)


def test_simulate_writes_the_run_and_its_metrics(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from upright import SimResult
    from upright.config import load_config
    from upright.sim.metrics import metrics

    out = tmp_path / "run"
    code, text, _ = run(capsys, "simulate", "--controller", "pid", "--out", str(out), "--json")
    assert code == 0
    report = json.loads(text)
    for name in ("run.csv", "run.npz", "plot.png", "metrics.json"):
        assert (out / name).stat().st_size > 0
    saved = SimResult.load(out / "run.npz")
    config = load_config(None)
    expected = metrics(saved, config.Q, config.R).as_dict()
    assert report["metrics"] == expected == json.loads((out / "metrics.json").read_text())
    assert saved.label == "pid" and saved.meta["force_limit"] == 5.0
    assert report["metrics"]["final_position"] > 1.0  # a tilt PID lets the base roll away


def test_compare_runs_every_controller(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, text, _ = run(capsys, "compare", "--out", str(tmp_path), "--json")
    assert code == 0
    rows = json.loads(text)["metrics"]
    assert set(rows) == {"lqr", "pid", "cascade", "place"}
    assert rows["lqr"]["fell"] is False and abs(rows["lqr"]["final_position"]) < 0.2
    assert (tmp_path / "compare.png").stat().st_size > 0
    code, text, _ = run(capsys, "compare", "--out", str(tmp_path))
    assert code == 0 and "time saturated" in text and "deg" in text


def test_unwritable_output_folder_exits_2(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code, out, err = run(capsys, "simulate", "--out", str(blocker / "sub"))
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "cannot create the folder" in err


def test_compare_estimators_on_one_loop(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, text, _ = run(capsys, "compare", "--estimators", "ekf,complementary", "--out",
                        str(tmp_path), "--json")
    assert code == 0
    rows = json.loads(text)["metrics"]
    assert set(rows) == {"ekf", "complementary"}
    ekf_rms = rows["ekf"]["estimation_rms"][2]
    assert ekf_rms < 0.5 * rows["complementary"]["estimation_rms"][2]
    code, _, err = run(capsys, "compare", "--estimators", "ekf,crystal-ball", "--out",
                       str(tmp_path))
    assert code == 2 and "crystal-ball" in err and len(err.strip().splitlines()) == 1


def test_simulate_with_sensors_from_the_config(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "sensed.toml"
    config.write_text("[sensors.imu]\nheight = 0.12\n[sensors.encoder]\ncounts_per_rev = 2000\n"
                      "[estimator]\nkind = \"ekf\"\n")
    code, text, _ = run(capsys, "simulate", str(config), "--out", str(tmp_path / "o"), "--json")
    assert code == 0
    report = json.loads(text)
    assert report["metrics"]["fell"] is False
    assert report["metrics"]["estimation_rms"][2] < math.radians(0.3)
    from upright import SimResult

    saved = SimResult.load(tmp_path / "o" / "run.npz")
    assert saved.meta["channels"] == ["accel_fwd", "accel_up", "gyro", "encoder"]
    assert saved.y.shape == (2000, 4) and "nis" in saved.diagnostics


def test_design_and_simulate_the_two_wheeled_robot(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "hobby.toml"
    config.write_text("[wheeled_robot]\n[battery]\ncharge = 0.8\n[safety]\n"
                      "[lqr]\nR = 100.0\n")
    code, out, _ = run(capsys, "design", str(config), "--json")
    assert code == 0
    report = json.loads(out)
    assert report["p"] is None and report["robot"]["gear_ratio"] == pytest.approx(46.85)
    motor = report["motor"]
    assert motor["battery_voltage"] == pytest.approx(9.9 + 0.8 * 2.7)
    assert len(motor["duty_gain"]) == 4 and motor["warning"] is None
    assert motor["stall_torque"] == pytest.approx(2 * 15.0 * 9.80665e-2 * 12.06 / 12.0, rel=0.05)
    assert report["reaction_torque"]["theta_ddot_ratio"] > 1.0
    code, out, _ = run(capsys, "design", str(config))
    assert code == 0 and "duty gain" in out and "reaction on the body" in out
    code, out, _ = run(capsys, "simulate", str(config), "--out", str(tmp_path / "o"), "--json")
    assert code == 0
    result = json.loads(out)
    assert result["metrics"]["fell"] is False
    assert abs(result["metrics"]["peak_force"]) <= 1.0  # the command is a duty
    code, out, _ = run(capsys, "simulate", str(config), "--out", str(tmp_path / "o"))
    assert "peak |duty|" in out and "peak |F|" not in out  # and the table says so
    seed = run(capsys, "simulate", "--out", str(tmp_path / "s"))[1]
    assert "peak |F|" in seed and "duty" not in seed
    strong = tmp_path / "strong.toml"
    strong.write_text("[wheeled_robot]\n[lqr]\nR = 0.001\n")
    code, out, _ = run(capsys, "design", str(strong), "--json")
    assert json.loads(out)["motor"]["warning"].startswith("the gains ask")


def test_animate_a_saved_run_and_require_balance(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from PIL import Image

    code, _, _ = run(capsys, "simulate", "--out", str(tmp_path / "r"))
    assert code == 0
    code, out, _ = run(capsys, "animate", str(tmp_path / "r" / "run.npz"), "--fps", "10")
    assert code == 0 and "100 frames" in out
    with Image.open(tmp_path / "r" / "run.gif") as gif:
        assert gif.n_frames == 100  # 10 s × 10 fps
    code, _, err = run(capsys, "animate", str(tmp_path / "missing.npz"))
    assert code == 2 and "no such file" in err
    (tmp_path / "junk.npz").write_text("not a run")
    code, _, err = run(capsys, "animate", str(tmp_path / "junk.npz"))
    assert code == 2 and "not an upright run file" in err and len(err.splitlines()) == 1
    fall = tmp_path / "fall.toml"
    fall.write_text("disturbance = []\n[scenario]\nx0 = [0, 0, 0.9, 0]\nduration = 2.0\n")
    code, _, err = run(capsys, "simulate", str(fall), "--out", str(tmp_path / "f"),
                       "--require-balance")
    assert code == 1 and "the run failed: the body reached the floor" in err
    code, _, _ = run(capsys, "simulate", str(fall), "--out", str(tmp_path / "f"))
    assert code == 0


@pytest.mark.parametrize("robot", ["seed", "hobby"])
def test_init_check_simulate_round_trip(robot: str, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / f"{robot}.toml"
    assert run(capsys, "init", "--robot", robot, str(path))[0] == 0
    text = path.read_text()
    assert "[scenario]" in text and "# " in text and "[sensors.imu]" in text
    code, out, _ = run(capsys, "check", str(path))
    assert (code, out.strip()) == (0, f"{path}: ok")
    code, out, _ = run(capsys, "simulate", str(path), "--out", str(tmp_path / "o"), "--json")
    assert code == 0 and json.loads(out)["metrics"]["fell"] is False
    code, _, err = run(capsys, "init", str(path))
    assert code == 2 and "exists already" in err


def test_the_help_says_what_the_commands_do_not_the_projects_history(
        capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 25: `upright --help` showed "(issue 14)" tags; `design --help` said "[robot] and
    [lqr]" for a wheeled robot too; `export --help` left out steady_kalman, the estimator the
    docs recommend for float."""
    import re

    from upright.app.cli import main

    texts = []
    for argv in (["--help"], ["design", "--help"], ["export", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        texts.append(" ".join(capsys.readouterr().out.split()))
    assert not re.search(r"\(issue \d+\)", texts[0])
    assert "[wheeled_robot]" in texts[1]
    assert "steady_kalman" in texts[2]


@pytest.mark.parametrize(("change", "says"), [
    (("com_height = 0.1 ", "com_height = 8 "),
     "wheeled_robot.com_height = 8 m: beyond any balancing robot's (0.01–2 m) — centimetres? "
     "8 centimetres is 0.08 m"),
    (("body_mass = 0.9 ", "body_mass = 900 "),
     "wheeled_robot.body_mass = 900 kg: beyond any balancing robot's (0.05–200 kg) — grams? "
     "900 grams is 0.9 kg"),
    (("counts_per_rev = 48.0 ", "counts_per_rev = 48.0 \nwheel_radius = 0.035"),
     None),
], ids=["com-in-cm", "mass-in-g", "two-wheel-radii"])
def test_check_warns_of_a_unit_slip_and_of_one_quantity_with_two_values(
        change: tuple[str, str], says: str | None, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 25: `com_height = 8` (centimetres typed as metres) passed and simulated; the wheel
    radius written in [wheeled_robot] and again in [sensors.encoder] could differ, and on the
    robot x was then off by their ratio, which the simulator (reading the encoder's) cannot
    show. check says so; the init configs get neither warning."""
    from upright.app.template import config_template

    text = config_template("hobby")
    assert change[0] in text
    path = tmp_path / "robot.toml"
    if change[1].endswith("0.035"):  # the encoder's own wheel_radius line, changed
        start = text.index("[sensors.encoder]")
        part = text[start:].replace("wheel_radius = 0.04 ", "wheel_radius = 0.035 ", 1)
        text, says = text[:start] + part, ("sensors.encoder.wheel_radius = 0.035 and "
                                           "wheeled_robot.wheel_radius = 0.04: one robot, two "
                                           "values; on the robot its distance is off by 0.875×")
    else:
        text = text.replace(change[0], change[1], 1)
    path.write_text(text)
    code, _, err = run(capsys, "check", str(path))
    err = " ".join(err.split())
    assert code == 0 and says is not None and says in err, err
    clean = tmp_path / "clean.toml"
    clean.write_text(config_template("hobby"))
    _, _, err = run(capsys, "check", str(clean))
    assert "beyond any" not in err and "two values" not in err
