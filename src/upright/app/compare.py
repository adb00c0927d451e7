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
commanded duty at which the loop's largest |z| reaches 1, found by bisection —
and the nonlinear run of the identified robot's scenario (its
push) under each design's controller and estimator.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from upright._checks import FloatArray
from upright.config.build import DesignConfig
from upright.control.design import discretize
from upright.errors import ConfigError
from upright.sim.metrics import metrics

__all__ = ["compare_designs", "gain_margins", "sampled_loop"]

GAIN_SEARCH = (1e-3, 1e3)


def sampled_loop(plant: DesignConfig, design: DesignConfig
                 ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(Φ, Γ, K_c, K_f) of ``design``'s LQR closing the loop around ``plant``'s robot at
    ``plant``'s rate and delay: x⁺ = Φ x + Γ u, u = −(K_c + K_f) x — K_c the commanded
    torque's part, K_f the mapper's back-EMF feed-forward (0: the mapper has none, the design
    is made with the motors' damping in the plant) — augmented with the delayed inputs when
    the delay is ≥ 1 period."""
    assert plant.scenario is not None
    dt = 1.0 / plant.scenario.rate
    K = design.lqr().K
    if plant.drive is None:
        model = plant.robot.linearize()
        A, B, K_c, K_f = model.A, model.B, K, np.zeros_like(K)
    else:
        from upright.actuate.pwm import duty_model

        true, mapper = plant.drive, design.drive
        if mapper is None:
            raise ConfigError("--compare: one config has [motor] and the other not: expected "
                              "the same robot, before and after identification")
        V = true.battery.open_circuit
        model = duty_model(plant.robot, true.motor, V, true.motors)
        A, B = model.A, model.B
        m = mapper.motor
        beta = mapper.motors * m.efficiency * m.torque_constant / m.resistance
        K_c, K_f = K / (beta * mapper.battery_voltage()), np.zeros_like(K)
    n, p = A.shape[0], B.shape[1]
    sampled = discretize(model, dt)
    Phi, Gamma = sampled.A, sampled.B
    delay = plant.delay_ticks
    if delay >= 1:  # u_k is applied `delay` periods after it is computed
        size = n + delay * p
        big = np.zeros((size, size))
        big[:n, :n] = Phi
        big[:n, n + (delay - 1) * p:] = Gamma
        for i in range(1, delay):
            big[n + i * p:n + (i + 1) * p, n + (i - 1) * p:n + i * p] = np.eye(p)
        G = np.zeros((size, p))
        G[n:n + p] = np.eye(p)
        gains = []
        for part in (K_c, K_f):
            wide = np.zeros((p, size))
            wide[:, :n] = part
            gains.append(wide)
        return big, G, gains[0], gains[1]
    return Phi, Gamma, np.asarray(K_c), np.asarray(K_f)


def _radius(Phi: FloatArray, Gamma: FloatArray, K: FloatArray, k: float,
            K_f: FloatArray | None = None) -> float:
    closed = Phi - Gamma @ (k * K + (0.0 if K_f is None else K_f))
    return float(np.max(np.abs(np.linalg.eigvals(closed))))


def gain_margins(Phi: FloatArray, Gamma: FloatArray, K: FloatArray,
                 K_f: FloatArray | None = None) -> tuple[float | None, float | None]:
    """The factors k below and above 1 on the commanded torque at which Φ − Γ (k K + K_f)
    first has |z| = 1 (bisection to 1e-6 relative; None when the loop stays stable to
    GAIN_SEARCH's end, or is unstable at 1)."""
    if _radius(Phi, Gamma, K, 1.0, K_f) >= 1.0:
        return None, None
    found: list[float | None] = []
    for end in GAIN_SEARCH:
        inside, outside = 1.0, end
        if _radius(Phi, Gamma, K, outside, K_f) < 1.0:
            found.append(None)
            continue
        while abs(outside / inside - 1.0) > 1e-6:
            middle = math.sqrt(inside * outside)
            if _radius(Phi, Gamma, K, middle, K_f) < 1.0:
                inside = middle
            else:
                outside = middle
        found.append(math.sqrt(inside * outside))
    return found[0], found[1]


def _loop(plant: DesignConfig, design: DesignConfig) -> dict[str, Any]:
    assert plant.scenario is not None
    Phi, Gamma, K_c, K_f = sampled_loop(plant, design)
    z = np.linalg.eigvals(Phi - Gamma @ (K_c + K_f))
    radius = float(np.max(np.abs(z)))
    down, up = gain_margins(Phi, Gamma, K_c, K_f)
    rate = plant.scenario.rate
    s = np.log(z[np.abs(z) > 0].astype(complex)) * rate
    return {"gains": design.lqr().K[0].tolist(),
            "stable": radius < 1.0, "largest_abs_z": radius,
            "poles_z": [[float(v.real), float(v.imag)] for v in z],
            "poles_s": [[float(v.real), float(v.imag)] for v in s],
            "gain_margin_down": down, "gain_margin_up": up}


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
