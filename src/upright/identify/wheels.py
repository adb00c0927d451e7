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
with the battery's sag (its share ρ = n R_b / R of the resistance, fitted; the back-EMF and the
gear's viscous part of k_V are told apart only through it). Each rest and the motion after it
has its own angle offset, taken from the motion, so that a small error does not accumulate;
the rests stay in, weighing as a few samples, to show a model that creeps where the wheel
stood. The deadband changes the model only where it passes one of the log's duties: it starts
at the breakaway (where a deadband that shows is), its cost is scanned over those duties with
the others held, and it is refitted at the best. Its interval is where the cost stays within
the χ² bound, widened by the ramp's duty while the encoder resolves the change; the others'
intervals are never narrower than a segment jackknife's and reach their refits at the
deadband interval's ends. The loop's latency — the time from reading the encoder to the PWM
taking the duty, during which the last duty still drives — is in the model as given (the log
cannot tell it from k_A: both lag the wheel, and fitted together k_A's interval reached 0 on
one log in ten); unmodelled, half a millisecond of it read as 3% more k_A (issue 26). When the
static friction's voltage k_S exceeds the deadband's, the
wheel does not start until k_S anyway and the deadband cannot be seen: it is reported as at
most the breakaway duty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from upright._checks import FloatArray
from upright.errors import ParameterError
from upright.identify.fit import Z95, Estimate, covariance, jackknife, unseen

__all__ = ["WheelFit", "fit_wheels"]

BoolArray = NDArray[np.bool_]
"""A mask of the samples a fit uses."""

CHI2_95 = 3.841458820694124  # χ²₁'s 95% quantile: the profile's bound
REST_WEIGHT = 5.0  # the samples a rest counts as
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
               step: float, name: str = "wheels", duty_name: str = "duty",
               latency: float = 0.0) -> WheelFit:
    """Fit one motor's log: ``duty`` applied (the PWM's, quantised: what the exported sketch
    logs), ``battery`` (V, at its terminals), the wheel's encoder ``angle`` (rad, relative to
    the body; one count ``step``), at times ``t``; ``latency`` (s) from each encoder read to
    the PWM taking that sample's duty."""
    t, duty, battery, angle = (np.asarray(a, dtype=np.float64) for a in (t, duty, battery, angle))
    for label, values in (("duty", duty), ("battery", battery), ("encoder", angle)):
        if values.size != t.size or not np.all(np.isfinite(values)):
            raise ParameterError(f"{name}.{label}", "missing or non-finite samples",
                                 "a finite value every sample")
    dt = float(np.median(np.diff(t)))
    warnings: list[str] = []
    if not np.any(duty != 0.0):
        raise ParameterError(duty_name, "0 throughout", "the wheels experiment's ramps "
                             "and steps (upright run --experiment wheels, or upright record "
                             "--experiment wheels on an Arduino)")
    if np.any(battery <= 0.0):
        k = int(np.argmax(battery <= 0.0))
        raise ParameterError("battery", f"{battery[k]:g} V at sample {k + 1}",
                             "the pack's terminal voltage, > 0 V (a monitor that reads 0 is "
                             "not wired, or the column is another's)")
    if np.max(np.abs(duty)) >= 1.0:
        warnings.append("the duty reached full scale: the steps saturate, the fit uses them "
                        "as they are (keep the script's peaks below 1)")
    moving = np.abs(np.gradient(angle)) > 0.0
    if np.count_nonzero(moving) < 20:
        raise ParameterError(f"{name}.encoder", "no motion", "a log of the wheels turning "
                             "under the ramps and steps (did the motors get power?)")
    if not (math.isfinite(latency) and 0.0 <= latency < dt):
        raise ParameterError("latency", latency, f"seconds from the encoder's read to the PWM's "
                             f"update, at least 0 and below the log's period ({dt:g} s)")
    log = _Log(duty, angle, battery, dt, latency)
    top = _breakaway(duty, angle, rest=max(round(0.25 / dt), 5))
    top = top if top is not None else float(np.max(np.abs(duty)))
    everything = np.ones(t.size, dtype=bool)
    p, deadband, inside, jac, fun = log.fit(log.guess(), top, everything)
    cov = covariance(jac, fun, lags=round(LAG_SECONDS / dt))
    sigma = np.where(unseen(jac), math.inf, np.sqrt(np.diag(cov)))
    # Quantisation of a slow wheel leaves errors correlated over seconds, which the
    # covariance underrates: the intervals are also never narrower than the jackknife's over
    # the log's segments (each left out in turn: one Gauss-Newton step from the whole fit).
    moved = np.isin(log.segment, np.unique(log.segment[moving]))  # segments that moved
    spread = jackknife(jac, fun, np.where(moved, log.segment, -1))
    if spread is not None:
        sigma = np.maximum(sigma, spread)
    # the deadband's uncertainty moves the others: refitted at its interval's ends, each
    # parameter's interval reaches what it is there
    blur = log.blur(p, deadband, step)
    low, high = min(inside[0], deadband - blur), max(inside[1], deadband + blur)
    visible = low > 0.0
    ends = [log.solve(end, p, everything)[0] for end in (low, high)] if visible else []
    lo = np.minimum.reduce([p - Z95 * sigma, *ends])
    hi = np.maximum.reduce([p + Z95 * sigma, *ends])
    sigma = np.maximum(p - lo, hi - p) / Z95
    estimates = [
        Estimate.normal("kS", p[0], sigma[0], "V", positive=True),
        Estimate.normal("kV", p[1], sigma[1], "V*s/rad", positive=True,
                        config="motor.torque_constant"),
        Estimate.normal("kA", p[2], sigma[2], "V*s^2/rad", positive=True),
        Estimate.normal("battery_share", p[3], sigma[3], "", positive=True),
    ]
    if not visible:
        estimates.append(Estimate("deadband", None, (0.0, top), "",
                                  f"no deadband shows: the wheel breaks away at duty {top:.3g}, "
                                  f"where its static friction (k_S = {p[0]:.3g} V) gives way "
                                  "anyway; the deadband is at most that", "motor.deadband"))
    else:
        estimates.append(Estimate("deadband", deadband, (low, high), "", "", "motor.deadband"))
    r = log.residual(p, deadband, everything) / log.weight
    motion = ~log.still
    rms = float(np.sqrt(np.mean(r[motion] ** 2)))
    total = float(np.sum((angle[motion] - angle[motion].mean()) ** 2))
    return WheelFit(estimates=tuple(estimates), t=t, angle=angle, model=angle + r,
                    r2=1.0 - float(np.sum(r[motion] ** 2)) / total, rms=rms,
                    warnings=tuple(warnings))


class _Log:
    """One motor's log, cut into segments (a rest and the motion after it, each with its own
    angle offset; the rests stay in: a model that creeps where the wheel stood still, inside
    the deadband, is wrong), and the model's residual on it."""

    def __init__(self, duty: FloatArray, angle: FloatArray, battery: FloatArray,
                 dt: float, latency: float = 0.0) -> None:
        self.duty, self.angle, self.battery, self.dt = duty, angle, battery, dt
        self.latency = latency
        moving = np.abs(np.gradient(angle)) > 0.0
        self.still = np.convolve(~moving, np.ones(5), mode="same") >= 5
        self.segment = np.cumsum(np.diff(np.concatenate([[False], self.still]).astype(int))
                                 == 1)
        # a rest weighs as REST_WEIGHT samples: its residual is one quantisation error held
        # (it only has to show a model that creeps); the offsets come from the motion
        rest_length = np.bincount(self.segment, weights=self.still)[self.segment]
        self.weight = np.where(self.still, np.sqrt(REST_WEIGHT / np.maximum(rest_length, 1)),
                               1.0)
        # the battery at rest (no duty: no current) is its open-circuit voltage; its sag
        # under load, ρ = n R_b / R, is fitted with the motor
        idle = duty == 0.0
        self.Voc = float(np.median(battery[idle] if np.any(idle) else battery))
        self.levels = np.unique(np.abs(duty))

    def blur(self, p: FloatArray, deadband: float, step: float) -> float:
        """The duty the ramp moves while the encoder resolves the wheel's change at the
        deadband: there the acceleration jumps by a = d V_oc / ((1 + ρ d²) kA), which shows as
        one count after √(2 q / a) (q one count)."""
        if deadband <= 0.0:
            return 0.0
        changes = np.abs(np.diff(self.duty))
        near = (np.abs(np.abs(self.duty[:-1]) - deadband) < 0.05 * deadband) & (changes > 0)
        if not np.any(near):
            return 0.0
        rate = float(np.median(changes[near])) / self.dt
        jump = deadband * self.Voc / ((1.0 + p[3] * deadband**2) * p[2])
        return rate * math.sqrt(2.0 * step / jump)

    def guess(self) -> FloatArray:
        """[kS, kV, kA, ρ] from SysId's own regression, u = kS sgn ω + kV ω + kA ω̇, where
        the wheel moves fast."""
        speed = np.gradient(self.angle, self.dt)
        fast = ~self.still & (np.abs(speed) > 0.2 * np.max(np.abs(speed)))
        accel = np.gradient(np.convolve(speed, np.ones(5) / 5, mode="same"), self.dt)
        X = np.column_stack([np.sign(speed), speed, accel])[fast]
        kS, kV, kA = np.maximum(np.abs(np.linalg.lstsq(X, (self.duty * self.battery)[fast],
                                                       rcond=None)[0]), [1e-3, 1e-3, 1e-5])
        return np.array([kS, kV, kA, 0.01, 0.01])

    def model(self, p: FloatArray, deadband: float) -> FloatArray:
        from upright.identify._kernels import wheel_angles

        return np.asarray(wheel_angles(p[2], p[1], p[0], deadband, self.duty, self.Voc, p[3],
                                       self.dt, p[4], self.latency))

    def residual(self, p: FloatArray, deadband: float, use: BoolArray) -> FloatArray:
        r = (self.model(p, deadband) - self.angle)[use]
        segment, motion = self.segment[use], ~self.still[use]
        counts = np.bincount(segment, weights=motion)  # each segment's offset, profiled out
        mean = np.bincount(segment, weights=r * motion) / np.where(counts > 0, counts, 1)
        return np.asarray((r - mean[segment]) * self.weight[use])

    def solve(self, deadband: float, x0: FloatArray, use: BoolArray
              ) -> tuple[FloatArray, FloatArray, FloatArray]:
        result = least_squares(lambda p: self.residual(p, deadband, use), x0,
                               x_scale=np.abs(x0) + np.array([0, 0, 0, 1e-2, 1e-2]),
                               bounds=(0.0, [np.inf, np.inf, np.inf, np.inf, 1.0]))
        return result.x, result.jac, result.fun

    def fit(self, x0: FloatArray, top: float, use: BoolArray, deadband: float | None = None
            ) -> tuple[FloatArray, float, tuple[float, float], FloatArray, FloatArray]:
        """The parameters, the deadband and its profile interval, the Jacobian and residual.

        The deadband's profile: fitted at ``deadband`` (default: the breakaway duty, where a
        deadband that shows is), then the cost scanned, the others held, over the duties the
        log holds below the breakaway (the model changes only where the deadband passes one);
        refitted at the best, scanned again about it, and refitted at the best of those."""
        profile: dict[float, tuple[float, FloatArray, FloatArray, FloatArray]] = {}
        levels = self.levels[self.levels <= top]
        candidates = np.concatenate([[0.0], (levels[:-1] + levels[1:]) / 2, [top]])
        if candidates.size > 80:  # a coarse pass first
            candidates = candidates[np.linspace(0, candidates.size - 1, 80).round().astype(int)]
        coarse = candidates
        db = top if deadband is None else deadband
        p = x0
        for _ in range(3):
            p, jac, fun = self.solve(float(db), p, use)
            profile[float(db)] = (float(fun @ fun), p, jac, fun)
            scan = {float(c): float(np.sum(self.residual(p, float(c), use) ** 2))
                    for c in candidates}
            db = min(scan, key=lambda c: scan[c])
            if db in profile:
                break
            spacing = float(np.max(np.diff(candidates))) if candidates.size > 1 else top
            near = levels[np.abs(levels - db) <= spacing]
            candidates = np.unique(np.concatenate([(near[:-1] + near[1:]) / 2, [db]]))
        best = min(profile, key=lambda db: profile[db][0])
        cost, p, jac, fun = profile[best]
        s2 = cost / max(fun.size - p.size - int(self.segment.max()) - 1, 1)
        scan = {float(db): float(np.sum(self.residual(p, float(db), use) ** 2))
                for db in np.union1d(coarse, candidates)}
        scan.update({db: row[0] for db, row in profile.items()})
        inside = sorted(db for db in scan if scan[db] - cost <= CHI2_95 * s2)
        below, above = self.levels[self.levels < inside[0]], self.levels[self.levels > inside[-1]]
        interval = (float(below[-1]) if below.size and inside[0] > 0 else 0.0,
                    float(above[0]) if above.size else top)
        return p, best, interval, jac, fun


def _breakaway(duty: FloatArray, angle: FloatArray, rest: int) -> float | None:
    """The smallest |duty| under which the wheel, still for ``rest`` samples while the duty
    grew, started to turn (None: it never started from rest). A slow wheel's counts come
    seconds apart too, so only a growing duty counts: a ramp up, or a step."""
    changed = np.diff(angle) != 0.0
    growing = np.abs(duty[1:]) >= np.abs(duty[:-1])
    # (a start under no duty is the last duty's, still driving through the loop's latency)
    starts = [k for k in range(rest, changed.size)
              if changed[k] and not changed[k - rest:k].any() and growing[k - 1]
              and duty[k] != 0.0]
    if not starts:
        return None
    return float(np.min(np.abs(duty[starts])))
