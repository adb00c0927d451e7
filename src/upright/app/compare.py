"""``upright design identified.toml --compare robot.toml``: what changed, and does the old design
still balance the robot as identified?

Each design (its LQR gains, and on a robot with motors the PWM mapper built from its own motor
numbers) closes the **sampled** loop around the identified robot: the plant's linear model at
the loop rate (zero-order hold, exact: the matrix exponential), with the identified motors'
back-EMF in the plant and the battery's voltage the mapper reads, and the config's delay in
loop periods. Linearised, the mapper asks d = u/(β V) of the motors (β = n η K/R its own, V
the battery it believes), so a design whose motor numbers are wrong commands another duty
than it means: the loop is u = −K_d x with K_d = K/(β V) in duty, the identified robot's
duty model (its back-EMF damping) the plant. Reported for each: the closed-loop poles (z, and
s = ln z / dt), whether the loop is stable, and its gain margins — the factors on the
commanded duty at which the loop goes unstable: the margins' own loop and solver
(:mod:`upright.robust.loops`, :mod:`upright.robust.margins`), the design's on another robot —
and the nonlinear run of the identified robot's scenario (its
push) under each design's controller and estimator.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from upright.config.build import DesignConfig
from upright.errors import ConfigError
from upright.sim.metrics import metrics

__all__ = ["compare_designs"]

def _loop(plant: DesignConfig, design: DesignConfig) -> dict[str, Any]:
    """``design``'s LQR (and its mapper's motor numbers) on ``plant``'s robot: the sampled
    loop of the margins (:func:`upright.robust.loops.sampled_loop`, broken at the duty),
    its closed-loop poles and its gain margins (:func:`upright.robust.margins.margins`)."""
    from upright.robust.loops import sampled_loop
    from upright.robust.margins import margins

    assert plant.scenario is not None
    loop = sampled_loop(plant, design=design)
    z = np.linalg.eigvals(loop.closed())
    radius = float(np.max(np.abs(z)))
    found = margins(loop, disk=False)
    rate = plant.scenario.rate
    s = np.log(z[np.abs(z) > 0].astype(complex)) * rate
    return {"gains": design.lqr().K[0].tolist(),
            "stable": radius < 1.0, "largest_abs_z": radius,
            "poles_z": [[float(v.real), float(v.imag)] for v in z],
            "poles_s": [[float(v.real), float(v.imag)] for v in s],
            "gain_margin_down": found.gain_down, "gain_margin_up": found.gain_up}


def compare_designs(identified: DesignConfig, old: DesignConfig) -> dict[str, Any]:
    """The old and the new design on the identified robot: their sampled loops and their
    nonlinear runs through the identified config's scenario."""
    if identified.turning or old.turning or type(identified.robot) is not type(old.robot):
        raise ConfigError("--compare: expected two configs of the same two-wheeled (or "
                          "seed) robot, before and after identification")
    scenario = identified.scenario
    assert scenario is not None
    result: dict[str, Any] = {"parameters": _changed(identified, old)}
    for name, design in (("old", old), ("new", identified)):
        loop = _loop(identified, design)
        suite = identified.sensors()
        kind = (identified.tables.estimator.kind if identified.tables else "ekf")
        run = scenario.simulate(
            identified.robot, design.controller("lqr"), actuator=identified.actuator,
            sensors=suite, estimator=None if suite is None else design.estimator(
                kind, suite, scenario.rate),
            seed=identified.seed, delay_ticks=identified.delay_ticks,
            tilt_limit=identified.tilt_limit, label=f"{name} design")
        loop["run"] = {"fell": run.status != "completed", "reason": run.reason,
                       "verdict": metrics(run).verdict,
                       "peak_tilt_deg": float(np.degrees(np.max(np.abs(run.x[:, 2]))))}
        result[name] = loop
    return result


def _changed(identified: DesignConfig, old: DesignConfig) -> dict[str, list[float]]:
    """The parameters that differ: {name: [old, identified]}."""
    changed: dict[str, list[float]] = {}
    for prefix, a, b in (("", old.robot.parameters, identified.robot.parameters),):
        for key, value in b.items():
            if not math.isclose(a.get(key, math.nan), value, rel_tol=1e-9):
                changed[prefix + key] = [a.get(key, math.nan), value]
    if identified.drive is not None and old.drive is not None:
        for key in ("resistance", "torque_constant", "efficiency", "friction_torque",
                    "deadband"):
            a, b = getattr(old.drive.motor, key), getattr(identified.drive.motor, key)
            if not math.isclose(a, b, rel_tol=1e-9):
                changed[f"motor.{key}"] = [a, b]
    return changed
