"""The margins table of docs/robust.md, made by code (test_duty_design checks the page holds it
as computed): each preset's loops, as `upright design` reports them."""

from __future__ import annotations

import copy
import tomllib
from typing import Any

from upright.app.template import config_template
from upright.config import parse_config
from upright.robust.loops import ideal_loop, sampled_loop, turning_loop
from upright.robust.margins import margins


def _cells(m: Any, dt: float | None) -> list[str]:
    if not m.stable:
        return ["unstable", "", "", "", ""]
    up = "∞" if m.gain_up is None else f"{m.gain_up:.3g}"
    delay = f"{1e3 * m.delay:.3g} ms"
    if m.delay_periods is not None:
        delay += f" ({m.delay_periods:.3g} periods)"
    disk = "—" if m.disk is None else f"{m.disk:.3g}"
    return [f"{m.gain_down:.3g}", up, f"{m.phase:.3g}°", delay, disk]


def margins_table() -> str:
    """The markdown table's rows (header included)."""
    rows = ["| robot | loop | gain down | gain up | phase | delay | disk α |",
            "|---|---|---|---|---|---|---|"]
    seed = parse_config(tomllib.loads(config_template("seed")))
    for name, loop in (("LQR, continuous", ideal_loop(seed)), ("LQR at 200 Hz",
                                                               sampled_loop(seed)),
                       ("LQR + EKF at 200 Hz", sampled_loop(seed, "ekf"))):
        rows.append("| seed | " + " | ".join([name, *_cells(margins(loop), loop.dt)]) + " |")
    hobby_data = tomllib.loads(config_template("hobby"))
    for label, kind in (("EKF", "ekf"), ("Kalman", "kalman"),
                        ("complementary (τ = 1 s)", "complementary"),
                        ("TiltKalman", "tilt_kalman")):
        data = copy.deepcopy(hobby_data)
        data["estimator"]["kind"] = kind
        hobby = parse_config(data)
        if kind == "ekf":
            for name, loop in (("LQR, continuous", ideal_loop(hobby)),
                               ("LQR at 200 Hz", sampled_loop(hobby))):
                rows.append("| hobby | " + " | ".join([name, *_cells(margins(loop), loop.dt)])
                            + " |")
        loop = sampled_loop(hobby, kind)
        rows.append("| hobby | " + " | ".join([f"LQR + {label} at 200 Hz",
                                               *_cells(margins(loop), loop.dt)]) + " |")
    turning = parse_config(tomllib.loads(config_template("turning")))
    for name, kind, broken in (("LQR + EKF at 200 Hz, both wheels", "ekf", "both"),
                               ("LQR + EKF at 200 Hz, one wheel", "ekf", "left")):
        loop = turning_loop(turning, kind, broken)
        rows.append("| turning | " + " | ".join([name, *_cells(margins(loop), loop.dt)])
                    + " |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(margins_table())
