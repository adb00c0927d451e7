"""``upright pil``: the exported sketch on the simulated board, in closed loop with the robot
(:mod:`upright.pil.run`), reported as text, JSON and a figure."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from upright._json import dumps as strict_json
from upright._outputs import staged
from upright.app.parser import EXIT_FAILED, EXIT_OK

__all__ = ["pil", "pil_numbers"]


def pil_numbers(run: Any, rate: float, reference: Any = None,
                margin: float | None = None, dlpf: float | None = None) -> dict[str, Any]:
    """The run's figures: memory, stack, cycles, deadlines, telemetry, the closed loop and
    the float-against-double differences."""
    fw = run.firmware
    step, loop = run.cycles("step"), run.cycles("loop")
    f_cpu = fw.board.f_cpu
    numbers: dict[str, Any] = {
        "board": fw.board.name, "mcu": fw.board.mcu, "clock_hz": f_cpu, "rate_hz": rate,
        "flash": {"used": fw.flash, "of": fw.board.flash},
        "sram": {"static": fw.sram, "of": fw.board.sram, "stack_used": run.stack_used,
                 "headroom": run.stack_headroom},
        "period_cycles": run.period_cycles,
        "step_cycles": step, "loop_cycles": loop,
        "ticks": int(run.loop_cycles.size), "late": run.late, "missed": run.missed,
        "telemetry_lines": len(run.telemetry),
        "max_tilt_deg": float(np.degrees(np.abs(run.theta).max())) if run.theta.size else None,
        "max_duty": float(np.abs(run.duty).max()) if run.duty.size else None,
        "fell_at": run.fell_at, "stopped_at": run.stopped_at, "crashed_at": run.crashed_at,
        "float_vs_double": {"duty": run.duty_error, "tilt_deg": math.degrees(run.tilt_error)},
        "double_twin": {"tilt_gap_deg": math.degrees(run.twin_tilt_gap),
                        "duty_gap": run.twin_duty_gap, "mapper_flips": run.twin_flips},
        "fits": run.fits,
        "latency_s": ({"median": float(np.median(run.latency)), "max": float(run.latency.max())}
                      if run.latency.size else None),
        "delay_margin_s": margin, "dlpf_delay_s": dlpf,
    }
    if reference is not None and run.t.size:
        theta = np.interp(run.t, reference.t, reference.x[:, 2])
        gap = np.degrees(np.abs(theta - run.theta))
        numbers["vs_design_run"] = {"max_tilt_gap_deg": float(gap.max()),
                                    "rms_tilt_gap_deg": float(np.sqrt(np.mean(gap ** 2))),
                                    "design_max_tilt_deg": float(np.degrees(
                                        np.abs(reference.x[:, 2]).max()))}
    return numbers


def _lines(n: dict[str, Any], estimator: str) -> list[str]:
    fw, sram, step, loop = n["flash"], n["sram"], n["step_cycles"], n["loop_cycles"]
    us = 1e6 / n["clock_hz"]
    lines = [
        f"upright pil: the {estimator} sketch on the simulated {n['mcu']} ({n['board']}, "
        f"{n['clock_hz'] / 1e6:g} MHz) at {n['rate_hz']:g} Hz ({n['period_cycles']:,} cycles "
        "a period)",
        f"  flash {fw['used']:,} of {fw['of']:,} bytes ({100 * fw['used'] / fw['of']:.0f}%); "
        f"SRAM {sram['static']:,} static + {sram['stack_used']:,} stack of {sram['of']:,} "
        f"({sram['headroom']:,} never touched)",
        f"  up_step(): {step['min']:,.0f} / {step['median']:,.0f} / {step['max']:,.0f} cycles "
        f"(min / median / max; {step['max'] * us / 1e3:.2f} ms, {step['percent']:.0f}% of the "
        "period)",
        f"  whole loop iteration: {loop['min']:,.0f} / {loop['median']:,.0f} / "
        f"{loop['max']:,.0f} cycles ({loop['percent']:.0f}% of the period); {n['late']} late "
        f"of {n['ticks']} ticks, {n['missed']} missed",
        f"  telemetry: {n['telemetry_lines']} lines on the UART",
    ]
    lat = n["latency_s"]
    if lat is not None:
        text = (f"  from the IMU's sample to the duty on the pins: {1e3 * lat['median']:.2f} ms "
                f"median, {1e3 * lat['max']:.2f} ms at most")
        if n["delay_margin_s"] is not None:
            dlpf = n["dlpf_delay_s"] or 0.0
            share = 100 * (lat["max"] + dlpf) / n["delay_margin_s"]
            text += (f"; with the DLPF's {1e3 * dlpf:.1f} ms (not simulated), {share:.0f}% of "
                     f"the design's {1e3 * n['delay_margin_s']:.1f} ms delay margin")
        lines.append(text)
    if n["crashed_at"] is not None:
        when = (f"{-n['crashed_at']:.3f} s before its loop began (in its start-up)"
                if n["crashed_at"] < 0 else f"at t = {n['crashed_at']:.3f} s")
        lines.append(f"  the firmware CRASHED {when}; the painted stack left "
                     f"{n['sram']['headroom']} bytes")
    elif n["fell_at"] is not None:
        lines.append(f"  the robot fell at t = {n['fell_at']:.3f} s")
    elif n["stopped_at"] is not None:
        lines.append(f"  the sketch stopped the motors at t = {n['stopped_at']:.3f} s")
    else:
        lines.append(f"  closed loop: stayed up, tilt at most {n['max_tilt_deg']:.2f}°, "
                     f"|duty| at most {n['max_duty']:.3f}")
    fd = n["float_vs_double"]
    if math.isfinite(fd["duty"]):
        lines.append(f"  float on the AVR against double on the host, the same inputs each "
                     f"tick: duty within {fd['duty']:.2g}, estimated tilt within "
                     f"{fd['tilt_deg']:.2g}°")
    tw = n["double_twin"]
    if math.isfinite(tw["tilt_gap_deg"]):
        lines.append(f"  the same closed loop with the step in double on the host (the same robot, "
                     f"noise and timing): tilt apart by at most {tw['tilt_gap_deg']:.3f}°, duty "
                     f"by at most {tw['duty_gap']:.3g} (and {tw['mapper_flips']} ticks where the "
                     "two fall either side of the PWM mapper's friction step at rest)")
    if "vs_design_run" in n:
        v = n["vs_design_run"]
        lines.append(f"  against `upright simulate`'s run of the design (no compute latency, "
                     f"its own noise): tilt apart by at most {v['max_tilt_gap_deg']:.2f}° "
                     f"(RMS {v['rms_tilt_gap_deg']:.2f}°)")
    lines.append("  fits the board and the period" if n["fits"] else
                 "  DOES NOT FIT: " + _why(n))
    return lines


def _why(n: dict[str, Any]) -> str:
    reasons = []
    if n["flash"]["used"] > n["flash"]["of"]:
        reasons.append("flash overflows")
    if n["sram"]["static"] > n["sram"]["of"] or n["sram"]["headroom"] <= 0:
        reasons.append("SRAM overflows (the stack meets the static data)")
    if n["late"] or n["missed"]:
        reasons.append(f"the loop overran its period on {n['late']} ticks "
                       f"({n['loop_cycles']['percent']:.0f}% at worst) and missed "
                       f"{n['missed']}: a slower rate or a lighter estimator")
    if n.get("crashed_at") is not None:
        reasons.append("the CPU crashed" + (" (its stack ran into the static data)"
                                            if n["sram"]["headroom"] <= 0 else ""))
    elif not n["ticks"]:
        reasons.append("the loop never ran a whole tick")
    return "; ".join(reasons) or "?"


def _figure(run: Any, reference: Any, path: Path) -> Path:
    import matplotlib

    from upright.app.figures import save_figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    top.plot(run.t, np.degrees(run.theta), label="on the simulated AVR (float)")
    if reference is not None:
        top.plot(reference.t, np.degrees(reference.x[:, 2]), "--",
                 label="upright simulate (double)")
    top.set_ylabel("tilt (°)")
    top.legend(loc="upper right", fontsize=8)
    bottom.plot(run.t, run.duty, label="duty from the H-bridge's pins")
    bottom.set_ylabel("duty")
    bottom.set_xlabel("t (s) from the loop's start")
    fig.suptitle("Processor-in-the-loop: the sketch on the chip against the design")
    save_figure(fig, path, dpi=100)
    return path


def _margin(config: Any, estimator: str) -> tuple[float | None, float | None]:
    """The design's delay margin through ``estimator`` (s) and the DLPF's group delay at DC
    (a 2nd-order Butterworth's √2/ω_c: what the readings lag the motion by)."""
    from upright.robust.loops import loop_margins

    margin = None
    for row in loop_margins(config, (estimator,)):
        if row["loop"] == estimator and row.get("delay_s") is not None:
            margin = float(row["delay_s"])
    suite = config.sensors(default=True)
    bandwidth = getattr(getattr(suite, "imu", None), "bandwidth", None)
    dlpf = (math.sqrt(2.0) / (2 * math.pi * bandwidth)
            if bandwidth is not None and math.isfinite(bandwidth) else None)
    return margin, dlpf


def pil(args: argparse.Namespace, config: Any, log: Any) -> int:
    """The command: build, run, report; exit 1 when the robot does not stay up or the sketch
    does not fit."""
    from upright.pil.run import run_pil

    scenario = config.scenario
    estimator = args.estimator
    from upright.sim.metrics import metrics

    with staged(args.out) as stage:
        log.detail(f"building the sketch for the {args.board or 'configured'} board and "
                   "running it on simavr")
        run = run_pil(config, stage.path, board=args.board, controller=args.controller,
                      estimator=estimator, duration=args.duration, retune=args.retune)
        reference = config.run(args.controller, estimator=estimator)
        numbers = pil_numbers(run, scenario.rate, reference, *_margin(config, estimator))
        rows = {}
        if run.t.size > 1:
            on_chip = run.result()
            on_chip.meta["disturbances"] = reference.meta.get("disturbances", [])  # its pushes
            rows = {"on the chip (float, simulated AVR)": metrics(on_chip).as_dict(),
                    "upright simulate (double)": metrics(reference).as_dict()}
        numbers["metrics"] = rows
        (stage.path / "pil.json").write_text(strict_json(numbers, indent=2) + "\n")
        _figure(run, reference, stage.path / "pil.png")
    if args.json:
        print(strict_json(numbers))
    else:
        for line in _lines(numbers, estimator):
            print(line)
        if rows:
            from rich.console import Console

            from upright.app.report import metrics_table

            Console().print(metrics_table(rows, "upright pil — the closed loop, on the chip "
                                                "and in the design's simulation",
                                          command="duty"))
        print(f"  wrote {Path(args.out) / 'pil.json'} and {Path(args.out) / 'pil.png'}")
    ok = numbers["fits"] and run.fell_at is None and run.stopped_at is None
    if not ok:
        print("upright: pil: " + (_why(numbers) if not numbers["fits"] else
                                  "the robot did not stay up on the chip"), file=sys.stderr)
    return EXIT_OK if ok else EXIT_FAILED
