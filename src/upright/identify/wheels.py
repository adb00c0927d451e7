r"""The wheels off the ground: PWM ramps and steps, as WPILib's SysId runs them, give each motor's
voltage balance — its static friction, back-EMF and inertia in volts — and the driver's deadband.

With the body held still and the wheels free in the air, each motor (constants at the output
shaft: resistance R, torque constant K = back-EMF constant, gearbox efficiency η, Coulomb
friction τ_c, its share of the gear train's viscous friction c/n and of the inertia the wheels
and rotors present, J/n) obeys, with u = duty × the battery's terminal voltage (0 inside the
deadband, where the driver gives no voltage),

    u = k_S sgn ψ̇ + k_V ψ̇ + k_A ψ̈,   k_S = R τ_c / (η K),   k_V = K + R c / (n η K),
                                        k_A = R J / (n η K)

— SysId's feed-forward constants, in V, V·s/rad and V·s²/rad at the wheel. They are all a
speed-only log can give: every torque is known only over R / (η K), so the torque scale comes
from the balancing experiment, where gravity is the known torque. k_V is the back-EMF constant
itself when the gear train's viscous friction is small (and the controller needs no more: the
robot's relative rotation sees K and c together).

The fit is the output error of the encoder's angle against the model solved exactly from rest
(exponentials between the speed's zero crossings, :func:`upright.identify._kernels.wheel_angles`),
one free angle offset per segment of motion so that a small error does not accumulate, the
residual the encoder's quantisation. The deadband, about which the angle is flat, is profiled:
the fit is repeated over a grid of deadbands, and its 95% interval is where the residual sum
stays within the χ² bound of its minimum. When the static friction's voltage k_S exceeds the
deadband's, the wheel does not start until k_S anyway and the deadband cannot be seen: it is
reported as at most the breakaway duty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from upright._checks import FloatArray
from upright.errors import ParameterError
from upright.identify.fit import Estimate, covariance, derived, unseen

__all__ = ["WheelFit", "fit_wheels"]

CHI2_95 = 3.841458820694124  # χ²₁'s 95% quantile: the profile's bound
LAG_SECONDS = 0.5  # the residuals' correlation the intervals allow for (Newey-West)


@dataclass(frozen=True)
class WheelFit:
    """One motor's fit: its estimates (k_S, k_V, k_A, deadband), the samples it used (``t``,
    ``angle`` and the ``model``'s, for the plot), R² and the residuals' RMS, and warnings."""

    estimates: tuple[Estimate, ...]
    t: FloatArray
    angle: FloatArray
    model: FloatArray
    r2: float
    rms: float
    warnings: tuple[str, ...]

    def __getitem__(self, name: str) -> Estimate:
        return next(e for e in self.estimates if e.name == name)


def fit_wheels(t: FloatArray, duty: FloatArray, battery: FloatArray, angle: FloatArray, *,
               step: float, name: str = "wheels") -> WheelFit:
    """Fit one motor's log: ``duty`` commanded, ``battery`` (V, at its terminals), the wheel's
    encoder ``angle`` (rad, relative to the body; one count ``step``), at times ``t``."""
    t, duty, battery, angle = (np.asarray(a, dtype=np.float64) for a in (t, duty, battery, angle))
    for label, values in (("duty", duty), ("battery", battery), ("encoder", angle)):
        if values.size != t.size or not np.all(np.isfinite(values)):
            raise ParameterError(f"{name}.{label}", "missing or non-finite samples",
                                 "a finite value every sample")
    dt = float(np.median(np.diff(t)))
    warnings: list[str] = []
    if np.max(np.abs(duty)) >= 1.0:
        warnings.append("the duty reached full scale: the steps saturate, the fit uses them "
                        "as they are (keep the script's peaks below 1)")
    moving = np.abs(np.gradient(angle)) > 0.0
    if np.count_nonzero(moving) < 20:
        raise ParameterError(f"{name}.encoder", "no motion", "a log of the wheels turning "
                             "under the ramps and steps (did the motors get power?)")
    speed = np.gradient(angle, dt)
    # segments: a rest and the motion after it, each with its own angle offset (the rests
    # stay in: a model that creeps where the wheel stood still, inside the deadband, is wrong)
    still = np.convolve(~moving, np.ones(5), mode="same") >= 5
    segment = np.cumsum(np.diff(np.concatenate([[False], still]).astype(int)) == 1)
    use = np.ones(t.size, dtype=bool)
    breakaway = _breakaway(duty, angle)
    # a first guess by SysId's own regression: u = kS sgn ω + kV ω + kA ω̇ where it moves fast
    u = duty * battery
    fast = ~still & (np.abs(speed) > 0.2 * np.max(np.abs(speed)))
    accel = np.gradient(np.convolve(speed, np.ones(5) / 5, mode="same"), dt)
    X = np.column_stack([np.sign(speed), speed, accel])[fast]
    guess = np.linalg.lstsq(X, u[fast], rcond=None)[0]
    guess = np.maximum(np.abs(guess), [1e-3, 1e-3, 1e-5])
    # the battery at rest (no duty: no current) is its open-circuit voltage; its sag under
    # load, ρ = n R_b / R, is fitted with the motor
    idle = duty == 0.0
    Voc = float(np.median(battery[idle] if np.any(idle) else battery))
    guess = np.array([guess[0], guess[1], 1e-3 * guess[1], guess[2], 0.01])

    def residual_at(p: FloatArray, deadband: float) -> FloatArray:
        from upright.identify._kernels import wheel_angles

        model = wheel_angles(p[3], p[1], p[2], p[0], deadband, duty, Voc, p[4], dt)
        r = (model - angle)[use]
        for s in np.unique(segment[use]):  # each segment's offset, profiled out
            mask = segment[use] == s
            r[mask] -= r[mask].mean()
        return np.asarray(r)

    def solve(deadband: float, x0: FloatArray) -> tuple[FloatArray, FloatArray, float,
                                                          FloatArray]:
        result = least_squares(lambda p: residual_at(p, deadband), x0,
                               x_scale=np.abs(x0) + np.array([0, 0, 1e-3, 0, 1e-2]),
                               bounds=(0.0, np.inf))
        return result.x, result.jac, float(result.fun @ result.fun), result.fun

    # the deadband's profile over the duties below the breakaway, refitted at 9 points; then,
    # about the best, at every duty the log holds (the model changes only where the deadband
    # passes one), the others held, and refitted at the best of those
    top = breakaway if breakaway is not None else float(np.max(np.abs(duty)))
    profile: dict[float, tuple[float, FloatArray, FloatArray, FloatArray]] = {}
    p = guess
    for db in np.linspace(0.0, top, 9):
        p, jac, cost, fun = solve(float(db), p)
        profile[float(db)] = (cost, p, jac, fun)
    coarse = min(profile, key=lambda db: profile[db][0])
    levels = np.unique(np.abs(duty))
    near = levels[(levels >= coarse - top / 8) & (levels <= min(coarse + top / 8, top))]
    candidates = np.unique(np.concatenate([(near[:-1] + near[1:]) / 2, [coarse]]))
    held = profile[coarse][1]
    scan = {float(db): float(np.sum(residual_at(held, float(db)) ** 2)) for db in candidates}
    fine = min(scan, key=lambda db: scan[db])
    if fine not in profile:
        p, jac, cost, fun = solve(fine, held)
        profile[fine] = (cost, p, jac, fun)
    deadband = min(profile, key=lambda db: profile[db][0])
    cost, p, jac, fun = profile[deadband]
    s2 = cost / max(fun.size - p.size - int(segment.max()) - 1, 1)
    scan = {float(db): float(np.sum(residual_at(p, float(db)) ** 2)) for db in candidates}
    scan.update({db: row[0] for db, row in profile.items()})
    inside = sorted(db for db in scan if scan[db] - cost <= CHI2_95 * s2)
    cov = covariance(jac, fun, lags=round(LAG_SECONDS / dt))
    sigma = np.where(unseen(jac), math.inf, np.sqrt(np.diag(cov)))
    estimates = [
        Estimate.normal("kS", p[0], sigma[0], "V", positive=True),
        Estimate.normal("kV", p[1] + p[2], derived(np.array([0, 1, 1, 0, 0.0]), cov),
                        "V*s/rad", positive=True, config="motor.torque_constant"),
        Estimate.normal("kA", p[3], sigma[3], "V*s^2/rad", positive=True),
        Estimate.normal("back_emf", p[1], sigma[1], "V*s/rad", positive=True),
        Estimate.normal("battery_share", p[4], sigma[4], "", positive=True),
    ]
    if inside[0] == 0.0:
        estimates.append(Estimate("deadband", None, (0.0, top), "",
                                  f"no deadband shows: the wheel breaks away at duty {top:.3g}, "
                                  f"where its static friction (k_S = {p[0]:.3g} V) gives way "
                                  "anyway; the deadband is at most that", "motor.deadband"))
    else:
        below = levels[levels < inside[0]]
        above = levels[levels > inside[-1]]
        estimates.append(Estimate("deadband", deadband,
                                  (float(below[-1]) if below.size else 0.0,
                                   float(above[0]) if above.size else top), "", "",
                                  "motor.deadband"))
    from upright.identify._kernels import wheel_angles

    model = wheel_angles(p[3], p[1], p[2], p[0], deadband, duty, Voc, p[4], dt)
    offsets = np.zeros(angle.size)
    for s in np.unique(segment[use]):
        mask = use & (segment == s)
        offsets[mask] = np.mean(angle[mask] - model[mask])
    total = float(np.sum((angle[use] - angle[use].mean()) ** 2))
    return WheelFit(estimates=tuple(estimates), t=t, angle=angle, model=model + offsets,
                    r2=1.0 - cost / total, rms=math.sqrt(cost / max(fun.size, 1)),
                    warnings=tuple(warnings))


def _breakaway(duty: FloatArray, angle: FloatArray, rest: int = 5) -> float | None:
    """The smallest |duty| under which the wheel, at rest for ``rest`` samples, started to
    turn (None: it never started from rest)."""
    changed = np.diff(angle) != 0.0
    starts = [k for k in range(rest, changed.size) if changed[k] and not changed[k - rest:k].any()]
    if not starts:
        return None
    return float(np.min(np.abs(duty[starts])))
