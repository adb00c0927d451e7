r"""The swing: the robot hung by its axle, swinging freely as an ordinary pendulum. From the
period of its swing comes the robot's inertia about the axle, and from its decay the hang's
friction; from a second swing with a known mass clamped to the body, the centre of mass's
height too.

Hung by a thread loop round each wheel hub, the whole robot swings about the axle's line: the
gearbox's friction holds the wheels to the body (the encoders stand still, and the fit checks
that they do), so the body, the wheels and the rotors turn together. For φ the angle from
hanging straight down,

    J φ̈ = −g M sin φ − c_p φ̇ − T_p sgn φ̇,    J = I + m l² + J_w + n J_m,    M = m l

— c_p and T_p the hang's viscous and Coulomb friction (of the thread and the air, not the
robot's: the gearbox's friction is what the wheels-off experiment measures). The fit finds
Ω² = g M / J, γ = c_p / J and κ = T_p / J, with the swing's start (φ₀, φ̇₀) and the gyro's
bias, by least squares of the gyro's pitch rate against the nonlinear model integrated from
the start (the output error: its residual is the gyro's white noise, so the fit's covariance
gives the 95% intervals). Samples at the gyro's full scale are left out, and said.

One swing gives only the ratio J / M. Chosen here: **two swings**, the second with a mass Δm
(weighed) clamped at a distance d (measured) below the axle, a point mass. With L = g / Ω² of
each swing (its equivalent simple pendulum's length),

    J = M L₁ and J + Δm d² = (M + Δm d) L₂   ⇒   M = Δm d (L₂ − d) / (L₁ − L₂),

so the centre of mass's height l = M / m needs only the body's mass m on a kitchen scale and a
ruler, not a knife edge, and the inertia follows: the body's own about its centre of mass is
I = J − m l² − J_w − n J_m (the wheels' and rotors' from the config). Clamp the mass far from
L₁ below the axle: at d = L₁ the swing does not change and nothing is learnt (the fit says
so). With one swing, the centre of mass's height must be given (``com_height``: balance the
body on an edge).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from upright._checks import FloatArray, positive
from upright.errors import ParameterError
from upright.identify.fit import Estimate, covariance, derived, jackknife

__all__ = ["SwingFit", "fit_swing", "identify_swing"]

SUBSTEPS = 4
MIN_SWINGS = 3
LAG_SECONDS = 0.5  # the residuals' correlation the intervals allow for (Newey-West)


@dataclass(frozen=True)
class SwingFit:
    """One swing's fit: p = [Ω², γ, κ, φ₀, φ̇₀, gyro bias, gyro scale error] and its
    covariance; the samples it used (``t``, the ``gyro`` and the ``model``, for the plot), its
    R² and residuals' RMS over the samples not clipped, and what the log warns of."""

    p: FloatArray
    cov: FloatArray
    t: FloatArray
    gyro: FloatArray
    model: FloatArray
    r2: float
    rms: float
    warnings: tuple[str, ...]

    @property
    def period(self) -> float:
        """The small-swing period 2π/Ω (s)."""
        return 2.0 * math.pi / math.sqrt(self.p[0])


NEAR_L1 = 20.0
"""How many times its uncertainty the loaded swing's length must differ from the bare one's
for the height's interval to hold (M ∝ 1/(L₁ − L₂); measured: at 0.9987 L₁, 3σ apart, l came
out 47% low outside its interval)."""


def saturated(values: FloatArray, *, least: int = 3) -> tuple[Any, str]:
    """The samples at a saturated register's rails, each side on its own, and the rails in
    words. A rail is a side's extreme value held by ``least`` samples or more (to half the
    reading's step): a 16-bit register saturates at +32767 and −32768 counts, one count apart,
    and a bias taken off moves both, so the two sides' limits differ (comparing |values| to
    the largest |value| missed the smaller side's clipped samples, which then bent the fit)."""
    values = np.asarray(values, dtype=np.float64)
    distinct = np.unique(values)
    steps = np.diff(distinct)
    tol = 0.5 * float(np.min(steps)) if steps.size else 0.0
    clipped = np.zeros(values.size, dtype=bool)
    said = []
    for extreme in (float(values.max()), float(values.min())):
        at = np.abs(values - extreme) <= tol
        if np.count_nonzero(at) >= least:
            clipped |= at
            said.append(f"{extreme:+.4g} rad/s")
    return clipped, " and ".join(said) or "none"


def fit_swing(t: FloatArray, gyro: FloatArray, *, encoder: FloatArray | None = None,
              step: float = 0.0, scale_sigma: float = 0.01, name: str = "swing") -> SwingFit:
    """Fit one swing's ``gyro`` (rad/s) at times ``t``; ``encoder`` (rad, one count ``step``)
    if logged, to check that the wheels turned with the body; ``scale_sigma`` the gyro's
    scale-factor uncertainty (the MPU-6050's: 1%)."""
    gyro = np.asarray(gyro, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if gyro.size != t.size or not np.all(np.isfinite(gyro)):
        raise ParameterError(f"{name}.gyro", "missing or non-finite samples",
                             "a finite pitch rate every sample")
    warnings: list[str] = []
    quiet = np.median(gyro[: max(gyro.size // 50, 5)])
    moved = np.flatnonzero(np.abs(gyro - quiet) > 0.2)
    if moved.size == 0:
        raise ParameterError(f"{name}.gyro", "no swing", "a log of the robot let go from an "
                             "angle (its pitch rate never passed 0.2 rad/s)")
    start = max(int(moved[0]) - 2, 0)
    end = int(moved[-1]) + 2
    t, gyro = t[start:end] - t[start], gyro[start:end]
    if encoder is not None and step > 0:
        turned = np.ptp(np.asarray(encoder, dtype=np.float64)[start:end]) / step
        if turned > 2:
            warnings.append(f"the wheels turned against the body ({turned:.0f} counts): hang "
                            "it so they swing with it, or the inertia comes out low")
    dt = float(np.median(np.diff(t)))
    clipped, rails = saturated(gyro)
    if np.any(clipped):
        warnings.append(f"{np.count_nonzero(clipped)} samples at the gyro's full scale "
                        f"({rails}) are left out: let it go from a smaller angle")
    x0, W = _start(t, gyro, dt, int(moved[0]) - start, name)
    keep = ~clipped

    def model(p: FloatArray) -> FloatArray:
        from upright.identify._kernels import swing_rates

        rates = swing_rates(p[0], p[1], p[2], p[3], p[4], t.size, dt, SUBSTEPS)
        return np.asarray((1.0 + (p[6] if p.size > 6 else 0.0)) * rates + p[5])

    # First the swing with the gyro's scale taken as right, which finds the noise; then the
    # scale error s too, with its prior 0 ± scale_sigma, the residuals in units of that noise:
    # s matters through the amplitude, as the period grows with it (T ≈ T₀(1 + φ₀²/16)).
    scale = np.array([W * W, 0.01 * W, 0.01 * W * W, 0.1, 0.1, 0.01, 0.01])
    lower = np.array([1e-6, 0.0, 0.0, -math.pi, -np.inf, -np.inf, -0.5])  # a hang damps
    upper = np.array([np.inf, np.inf, np.inf, math.pi, np.inf, np.inf, 0.5])
    first = least_squares(lambda p: (model(p) - gyro)[keep], x0, x_scale=scale[:6],
                          bounds=(lower[:6], upper[:6]))
    noise = float(np.sqrt(np.mean(first.fun**2)))

    def residual(p: FloatArray) -> FloatArray:
        return np.append((model(p) - gyro)[keep] / noise, p[6] / scale_sigma)

    result = least_squares(residual, np.append(first.x, 0.0), x_scale=scale,
                           bounds=(lower, upper))
    residuals = result.fun[:-1] * noise
    # residuals in units of the noise, correlated over a while (the bias walks, the DLPF), the
    # scale's prior a prior
    cov = covariance(result.jac, result.fun, lags=round(LAG_SECONDS / dt), priors=1)
    # and never narrower than a jackknife's over its seconds (what the model leaves out, the
    # bias's walk, varies along the swing): each left out in turn, one Gauss-Newton step
    second = np.append(np.flatnonzero(keep) // max(round(1.0 / dt), 1), -1)
    spread = (jackknife(result.jac, result.fun, second)
              if np.unique(second[second >= 0]).size >= 5 else None)
    if spread is not None:
        sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
        widen = np.maximum(1.0, spread / sd)
        cov = cov * np.outer(widen, widen)
    total = float(np.sum((gyro[keep] - gyro[keep].mean()) ** 2))
    return SwingFit(p=result.x, cov=cov, t=t, gyro=gyro, model=model(result.x),
                    r2=1.0 - float(residuals @ residuals) / total,
                    rms=float(np.sqrt(np.mean(residuals**2))), warnings=tuple(warnings))


def _start(t: FloatArray, gyro: FloatArray, dt: float, first: int, name: str
           ) -> tuple[FloatArray, float]:
    """Where the swing's fit starts: Ω² from the zero crossings' period, the damping from the
    peaks' decay, the amplitude from the first peak (``first``: the sample it first moved),
    and the bias as the mean over whole swings; and the swing's Ω (rad/s)."""
    bias = float(np.median(gyro))
    for _ in range(2):  # the bias as the mean over whole swings, then its zero crossings again
        rate = gyro - bias
        crossings = np.flatnonzero(np.diff(np.sign(rate)) != 0)
        if crossings.size < 2 * MIN_SWINGS:
            raise ParameterError(f"{name}.gyro", f"{crossings.size // 2} swings",
                                 f"at least {MIN_SWINGS} full swings before it stops: let it "
                                 "go from further out, or log longer")
        whole = crossings[0] + 1, crossings[-1 - (crossings.size - 1) % 2] + 1
        bias = float(np.mean(gyro[whole[0]:whole[1]]))
    # the crossings between samples, linearly; the half period is their slope in their index
    a, b = rate[crossings], rate[crossings + 1]
    times = t[crossings] + dt * a / (a - b)
    period = 2.0 * float(np.polyfit(np.arange(times.size), times, 1)[0])
    W = 2.0 * math.pi / period
    peak = float(np.max(np.abs(rate[: crossings[2]])))
    last = float(np.max(np.abs(rate[crossings[-3]:])))
    span = float(t[crossings[-3]] - t[crossings[0]])
    gamma = 2.0 * math.log(max(peak, 1e-9) / max(last, 1e-9)) / max(span, dt)
    direction = math.copysign(1.0, rate[first])
    x0 = np.array([W * W, max(gamma, 1e-3), 1e-3, -direction * min(peak / W, 3.0),
                   rate[0], bias])
    return x0, W


def identify_swing(bare: SwingFit, *, body_mass: float, turning_with: float,
                   loaded: SwingFit | None = None, added_mass: float = 0.0,
                   added_distance: float = 0.0, com_height: float | None = None,
                   gravity: float = 9.81) -> list[Estimate]:
    """The body's parameters from a bare swing and either a ``loaded`` swing (``added_mass``
    kg at ``added_distance`` m below the axle) or the measured ``com_height``.
    ``turning_with`` is J_w + n J_m, the wheels' and rotors' inertia that swing with the body
    (kg·m², from the config), taken off J to give the body's own inertia."""
    m = positive("body_mass", body_mass, "kg")
    g = gravity
    p, cov = bare.p, bare.cov
    L1 = g / p[0]
    if loaded is not None:
        dm = positive("added_mass", added_mass, "kg")
        d = positive("added_distance", added_distance, "m")
        L2 = g / loaded.p[0]
        if not abs(L1 - L2) > 1e-9 * L1:  # the same swing twice: nothing to divide by (a
            # mass near L₁ differs a little, and its interval says how little it teaches)
            raise ParameterError("loaded", f"a swing of length {L2:.6g} m, the bare one's",
                                 "a loaded swing whose length differs from the bare one's: "
                                 "not the same log twice")
        spread = math.hypot(L1 * math.sqrt(cov[0, 0]) / p[0],
                            L2 * math.sqrt(loaded.cov[0, 0]) / loaded.p[0])
        if not abs(L1 - L2) > NEAR_L1 * spread:  # M ∝ 1/(L₁ − L₂): its interval fails, and
            # every estimate comes from M (J = M L₁): none is given
            why = (f"the added mass at {d:.3g} m is too near the bare swing's length L₁ = "
                   f"{L1:.3g} m: the loaded swing's length differs by {abs(L1 - L2):.2g} m, "
                   f"under {NEAR_L1:g}× its uncertainty ({spread:.2g} m), which no height "
                   f"can be read from; put it at 1.5–2.5 L₁ ({1.5 * L1:.3g}–{2.5 * L1:.3g} m)")
            return [Estimate(name, None, None, unit, why, config) for name, unit, config in (
                ("com_height", "m", "wheeled_robot.com_height"),
                ("axle_inertia", "kg·m²", ""),
                ("body_inertia", "kg·m²", "wheeled_robot.body_inertia"),
                ("hang_viscous", "N·m·s/rad", ""), ("hang_coulomb", "N·m", ""))]
        M = dm * d * (L2 - d) / (L1 - L2)
        # M's and J's gradients in (Ω₁², Ω₂²), through L = g/Ω²: dL/dΩ² = −L/Ω²
        dL = np.array([-L1 / p[0], -L2 / loaded.p[0]])
        gM = np.array([-M / (L1 - L2), (dm * d + M) / (L1 - L2)]) * dL
        gJ = gM * L1 + np.array([M * dL[0], 0.0])
        covW = np.diag([cov[0, 0], loaded.cov[0, 0]])
        l, J = M / m, M * L1
        sigma_l, sigma_J = derived(gM, covW) / m, derived(gJ, covW)
        cov_lJ = float(gM @ covW @ gJ) / m
    elif com_height is not None:
        l = positive("com_height", com_height, "m")
        J = m * l * L1
        sigma_l, sigma_J, cov_lJ = 0.0, J / p[0] * math.sqrt(cov[0, 0]), 0.0
    else:
        raise ParameterError("com_height", None, "the centre of mass's height (m), or a second "
                             "swing with a known added mass")
    I = J - m * l * l - turning_with
    sigma_I = math.sqrt(max(sigma_J**2 + (2 * m * l * sigma_l) ** 2 - 4 * m * l * cov_lJ,
                            0.0))
    c = p[1] * J
    sigma_c = math.sqrt(cov[1, 1] * J * J + p[1] ** 2 * sigma_J**2)
    Tc = p[2] * J
    sigma_Tc = math.sqrt(cov[2, 2] * J * J + p[2] ** 2 * sigma_J**2)
    estimates = [
        Estimate.normal("axle_inertia", J, sigma_J, "kg·m²", positive=True),
        Estimate.normal("body_inertia", I, sigma_I, "kg·m²", positive=True,
                        config="wheeled_robot.body_inertia"),
        Estimate.normal("hang_viscous", c, sigma_c, "N·m·s/rad", positive=True),
        Estimate.normal("hang_coulomb", Tc, sigma_Tc, "N·m", positive=True),
    ]
    if loaded is not None:
        estimates.insert(0, Estimate.normal("com_height", l, sigma_l, "m", positive=True,
                                            config="wheeled_robot.com_height"))
    return estimates
