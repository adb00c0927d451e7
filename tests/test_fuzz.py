"""A fuzzer (hypothesis) over configs and command lines, with a fixed budget and a fixed seed
(``derandomize``) so that CI runs the same cases each time.

Valid configs — the seed's defaults, the hobby robot, sensors, a safety layer — are mutated at
random: a key set to a hostile value (negative, zero, huge, tiny, non-finite, the wrong type,
deeply nested), a key removed, an unknown key added. Each mutated config goes through `check`
and through a command that uses it; command lines are also put together at random from the
commands' flags. Whatever happens:

- the exit code is 0, 1 or 2 (never 3, an internal error, and never a traceback);
- an exit 2 prints one line on stderr and leaves no new or partial file in the output folder;
- every JSON output parses with a parser that refuses NaN and Infinity.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from upright.app.cli import main

SHORT = {"scenario": {"duration": 1.0, "rate": 200.0, "substeps": 2},
         "disturbance": [{"kind": "push", "time": 0.5, "impulse": 0.2}]}
BASES: list[dict[str, Any]] = [
    SHORT,
    {**SHORT, "sensors": {"imu": {}, "encoder": {}}, "estimator": {"kind": "kalman"}},
    {**SHORT, "wheeled_robot": {}, "battery": {"charge": 0.8}, "safety": {},

         "lqr": {"Q": [1000.0, 1.0, 10.0, 1.0], "R": 100.0},
         "scenario": {"duration": 1.0, "rate": 200.0, "substeps": 2}},
    {**SHORT, "pid": {"kp": 30.0, "kd": 2.0, "output_limit": 5.0},
     "cascade": {"max_tilt_deg": 10.0}, "actuator": {"max_force": 4.0}},
]
KEYS = {  # where a mutation lands: (table, key) pairs of the config's schema
    "robot": ["base_mass", "body_mass", "com_height", "gravity", "pivot_friction",
              "base_friction", "inertia"],
    "wheeled_robot": ["body_mass", "com_height", "wheel_radius", "wheel_mass"],
    "scenario": ["duration", "rate", "substeps", "delay_ticks", "seed", "tilt_limit_deg", "x0"],
    "lqr": ["Q", "R"],
    "actuator": ["max_force"],
    "pid": ["kp", "ki", "kd", "output_limit", "derivative", "anti_windup"],
    "cascade": ["max_tilt_deg", "outer_every", "inner_kp", "outer_kd"],
    "place": ["poles"],
    "sensors": ["imu", "encoder"],
    "estimator": ["kind", "tau", "force_sigma"],
    "battery": ["charge", "cells"],
    "safety": ["tilt_cutoff_deg", "hold_time"],
    "runtime": ["rate", "max_late", "block_rows", "window", "on_log_failure", "spin"],
}
EXTREMES = [0, -1, 2**63, 10**9, 0.0, -0.5, 1e-300, 1e200, 1e300, -1e300, math.inf, -math.inf,
            math.nan, 1e6, 1e-9]
HOSTILE = st.one_of(  # numbers most of the time, the extremes first among them
    st.sampled_from(EXTREMES), st.sampled_from(EXTREMES), st.sampled_from(EXTREMES),
    st.sampled_from(["", "fast", "ekf", "clamping", "measured", "+x", "💥"]),
    st.sampled_from([True, False, [], [1.0], [0.0, 0.0, 0.1, 0.0], [1, 1, 10, 1],
                     [[1.0, 2.0]], [-1.0, -2.0, -3.0, -4.0], {"a": 1}, [[[[[0]]]]]]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**40), max_value=2**40),
)


@st.composite
def configs(draw: st.DrawFn) -> dict[str, Any]:
    config = json.loads(json.dumps(draw(st.sampled_from(BASES))))  # a deep copy
    for _ in range(draw(st.integers(1, 3))):
        table = draw(st.sampled_from(sorted(KEYS)))
        action = draw(st.sampled_from(["set", "set", "set", "remove", "unknown"]))
        if action == "remove":
            config.pop(table, None)
            continue
        place = config.setdefault(table, {})
        if not isinstance(place, dict):
            continue
        key = draw(st.sampled_from(KEYS[table])) if action == "set" else "no_such_key"
        place[key] = draw(HOSTILE)
    return config


def toml_text(config: dict[str, Any]) -> str:
    try:
        return tomli_w.dumps(config)
    except (TypeError, ValueError):  # nan/inf and mixed arrays: written by hand
        lines = []
        for table, values in config.items():
            if isinstance(values, list):
                for item in values:
                    lines.append(f"[[{table}]]")
                    lines += [f"{k} = {_value(v)}" for k, v in item.items()]
                continue
            lines.append(f"[{table}]")
            lines += [f"{k} = {_value(v)}" for k, v in values.items()]
        return "\n".join(lines) + "\n"


def _value(v: Any) -> str:
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def strict_json(text: str) -> Any:
    def refuse(constant: str) -> Any:
        raise AssertionError(f"{constant} in JSON output")

    return json.loads(text, parse_constant=refuse)


def files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def judge(argv: list[str], folder: Path, capsys: pytest.CaptureFixture[str]) -> int:
    """Run the command line and check what every run must satisfy; its exit code."""
    before = files(folder)
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's own usage errors
        code = int(exit_.code or 0)
    out, err = capsys.readouterr()
    assert code in (0, 1, 2), f"{argv}: exit {code}: {err[-800:]}"
    assert "Traceback" not in err, f"{argv}: {err[-800:]}"
    if code == 2:
        lines = [line for line in err.strip().splitlines() if line]
        if argv[0] == "check":  # check lists every problem: a line each
            assert all(line.startswith("upright") and "error: " in line for line in lines), err
        else:
            assert len(lines) == 1, f"{argv}: {err}"
        new = files(folder) - before
        assert not new, f"{argv}: exit 2 left {sorted(new)}"
    if "--json" in argv and code in (0, 1) and out.strip():
        strict_json(out.strip().splitlines()[-1])
    assert not [p for p in folder.rglob("*.partial")], f"{argv}: a partial folder was left"
    return code


FUZZ = settings(max_examples=20, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


def test_the_fuzzers_starting_points_are_valid(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    for i, base in enumerate(BASES):
        path = tmp_path / f"{i}.toml"
        path.write_text(toml_text(base))
        assert main(["check", str(path)]) == 0, capsys.readouterr().err


@settings(FUZZ, max_examples=50)
@given(config=configs(), command=st.sampled_from(["simulate", "design", "export"]),
       json_out=st.booleans())
def test_mutated_configs_never_crash_and_never_leave_half_written_files(
        config: dict[str, Any], command: str, json_out: bool, tmp_path_factory: Any,
        capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "robot.toml"
    path.write_text(toml_text(config))
    checked = judge(["check", str(path)], folder, capsys)
    extra = {"simulate": ["--out", str(folder / "out")],
             "export": ["--target", "json", "--out", str(folder / "out")]}.get(command, [])
    code = judge([command, str(path), *extra, *(["--json"] if json_out else [])], folder,
                 capsys)
    if checked == 2:  # what check refuses, the command refuses too
        assert code == 2, f"{command} accepted what check refused: {config}"


_RUN: list[Path] = []


def _saved_run(factory: Any) -> Path:
    """One `upright simulate` folder for every example (made once)."""
    if not _RUN:
        folder = factory.mktemp("saved") / "sim"
        assert main(["simulate", "--out", str(folder)]) == 0
        _RUN.append(folder)
    return _RUN[0]


FLAGS = {
    "simulate": [["--controller", "pid"], ["--controller", "tank"], ["--engine", "python"],
                 ["--require-balance"], ["--json"], ["-v"]],
    "design": [["--json"], ["-v"], ["--compare"]],
    "plot": [["--out", "{dir}/p.png"], ["--out", "{dir}/p.txt"], ["--json"]],
    "animate": [["--fps", "5"], ["--fps", "-1"], ["--fps", "1e9"], ["--out", "{dir}/a.avi"],
                ["--out", "{dir}/a.gif"]],
    "export": [["--target", "c"], ["--target", "verilog"], ["--precision", "half"],
               ["--estimator", "ekf"], ["--controller", "cascade"]],
    "run": [["--sim"], ["--virtual"], ["--duration", "0.2"], ["--duration", "nan"],
            ["--force"], ["--json"]],
    "check": [["--json"], ["-v"]],
    "init": [["--robot", "hobby"], ["--robot", "tank"], ["--force"]],
}


@settings(FUZZ, max_examples=8)
@given(command=st.sampled_from(sorted(FLAGS)), data=st.data())
def test_random_command_lines_are_exit_0_1_or_2_with_one_line(
        command: str, data: st.DataObject, tmp_path_factory: Any,
        capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path_factory.mktemp("argv")
    import shutil

    shutil.copytree(_saved_run(tmp_path_factory), folder / "sim")  # a run to plot and animate
    chosen = data.draw(st.lists(st.sampled_from(FLAGS[command]), max_size=3, unique_by=str))
    positional = data.draw(st.sampled_from(
        {"plot": [str(folder / "sim" / "run.npz"), str(folder / "missing.npz")],
         "animate": [str(folder / "sim" / "run.npz"), str(folder / "sim" / "metrics.json")],
         "init": [str(folder / "new.toml"), str(folder / "sim")]}.get(command, [None])))
    argv = [command, *([positional] if positional else [])]
    for flags in chosen:
        argv += [f.format(dir=folder) for f in flags]
    if command == "run":
        argv += ["--log", str(folder / "r.uplog")]
        if "--sim" in argv:
            argv += ["--virtual"] if "--virtual" not in argv else []
            argv += ["--duration", "0.2"] if "--duration" not in argv else []
    if command in ("simulate", "export"):
        argv += ["--out", str(folder / "out")]
    judge(argv, folder, capsys)
