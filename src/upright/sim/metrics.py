"""Numbers that judge a run: how far it leaned and drifted, how long it took, what it cost.

Definitions (all on the physics grid of a single run):

- **settling time**: the time from the last disturbance (or from 0) until the tilt stays
  inside its band for good, |θ| ≤ ``tilt_band`` (default 1° = 0.01745 rad); ``None`` when it
  never does (or fell). **position settling time**: the same for the base,
  |x − x_end| ≤ ``position_band`` (default 2 cm), x_end where the base ends: the slow drift
  back is usually what takes longest.
- **overshoot**: after the largest excursion of θ (the peak), the largest swing to the other
  side, in rad, and as a fraction of the peak (``overshoot_ratio``).
- **cost**: ∫ (xᵀQx + uᵀRu) dt (with Q, R given), the quantity LQR minimises; xᵀQx by the
  trapezoidal rule, uᵀRu exactly (u is held constant over each physics step). For a small x₀
  under LQR it approaches x₀ᵀPx₀. ``None`` for the turning robot, whose runs follow commands
  away from the origin (its forces are its two torques, their squares summed in the effort).
- **estimation error** (runs with sensors): RMS and peak of x̂_k − x(t_k) per state, x(t_k)
  being the state the sensors sampled.
- **saturated fraction**: the share of control ticks where the applied force is at the
  actuator's limit or differs from the command (a PID clips itself to the limit it is told).
- **fell** is true for a run that reached the floor or whose state stopped being finite
  (``status == "diverged"``: a diverged run is not a balanced one).
- **verdict**: what the run did, judged by more than not reaching the floor — "fell"; else
  "drifted" when the base ended further than ``drift_limit`` from its start (default 1 m; not
  for the robot that turns, which drives); else "chatter" when over the run's last quarter the
  command sat at the actuator's limit more than 20% of the ticks and flipped side at least
  once a second;
  else "limit cycle" when over the run's last eighth the tilt still swings more than
  ``cycle_band`` peak to peak (default 2°) and no less than 0.7 of the eighth before (a swing
  that decays is settling) or more than twice the band, the disturbances all in the run's
  first half; else "up".
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from upright.control.design import weight_Q, weight_R
from upright.errors import ParameterError
from upright.sense.sensors import G0
from upright.sim.results import SimResult

__all__ = ["VERDICTS", "Metrics", "metrics"]

VERDICTS = ("up", "fell", "drifted", "chatter", "limit cycle")
"""What a run did (:func:`metrics`'s ``verdict``): only "up" is a run that stayed up well."""


@dataclass(frozen=True)
class Metrics:
    """What :func:`metrics` measures (SI: rad, m, N, s)."""

    fell: bool
    fell_at: float | None
    settling_time: float | None
    position_settling_time: float | None
    peak_tilt: float
    overshoot: float
    overshoot_ratio: float
    rms_tilt: float
    peak_position: float
    final_position: float
    peak_force: float
    rms_force: float
    effort: float
    saturated_fraction: float
    cost: float | None
    estimation_rms: list[float] | None = None
    estimation_peak: list[float] | None = None
    verdict: str = "up"

    def as_dict(self) -> dict[str, Any]:
        """The metrics as a JSON-friendly dict."""
        return asdict(self)


def metrics(result: SimResult, Q: ArrayLike | None = None, R: ArrayLike | None = None, *,
            tilt_band: float = math.radians(1.0), position_band: float = 0.02,
            drift_limit: float = 1.0, cycle_band: float = math.radians(2.0)) -> Metrics:
    """Measure a single run (see this module's docstring for the definitions)."""
    if result.is_batch:
        raise ParameterError("result", "a batch", "a single run (use result.robot(i))")
    t, x, u = result.t, result.x, result.u
    u2 = np.sum(u * u, axis=1)  # the turning robot's two torques: their squares summed
    theta = x[:, 2]
    peak_index = int(np.argmax(np.abs(theta)))
    peak = float(abs(theta[peak_index]))
    side = math.copysign(1.0, theta[peak_index]) if peak > 0 else 1.0
    after = -side * theta[peak_index:]
    overshoot = float(max(0.0, after.max())) if after.size else 0.0
    cost = None
    if (Q is not None or R is not None) and x.shape[1] == 4:  # a regulator: about the origin
        Qm = weight_Q(np.diag([0.0] * 4) if Q is None else Q, 4)
        Rm = weight_R(1e-300 if R is None else R, 1)
        state_cost = np.trapezoid(np.einsum("ij,jk,ik->i", x, Qm, x), t)
        cost = float(state_cost + Rm[0, 0] * _held_integral(u2, t))
    held, commanded = result.u_held, result.u_cmd
    limit = result.meta.get("force_limit")
    at_limit = held != commanded
    if limit is not None:
        at_limit |= np.abs(held) >= limit * (1.0 - 1e-12)
    saturated = float(np.mean(np.any(at_limit, axis=1))) if held.size else 0.0
    fell = bool(result.fell) or result.status == "diverged"  # a diverged run is not balanced
    return Metrics(
        fell=fell,
        fell_at=result.fell_at,
        settling_time=_settling(result, np.abs(theta) > tilt_band),
        position_settling_time=_settling(result, np.abs(x[:, 0] - x[-1, 0]) > position_band),
        peak_tilt=peak,
        overshoot=overshoot,
        overshoot_ratio=overshoot / peak if peak > 0 else 0.0,
        rms_tilt=_rms(theta, t),
        peak_position=float(np.max(np.abs(x[:, 0]))),
        final_position=float(x[-1, 0]),
        peak_force=float(np.max(np.abs(u))),
        rms_force=math.sqrt(_held_integral(u2, t) / max(t[-1] - t[0], 1e-300)),
        effort=_held_integral(u2, t),
        saturated_fraction=saturated,
        cost=cost,
        **_estimation(result),
        verdict=_verdict(result, fell, at_limit, drift_limit, cycle_band),
    )


def _verdict(result: SimResult, fell: bool, at_limit: np.ndarray, drift_limit: float,
             cycle_band: float) -> str:
    """The module docstring's verdict (``fell``: as :func:`metrics` judged it)."""
    if fell:
        return "fell"
    x, t = result.x, result.t
    if x.shape[1] == 4 and abs(float(x[-1, 0] - x[0, 0])) > drift_limit:
        return "drifted"  # it ended that far away (an excursion it comes back from is not)
    if t.size < 2 or t[-1] <= t[0]:
        return "up"
    quarter = t[0] + 0.75 * (t[-1] - t[0])  # the run's last quarter starts here
    late = t >= quarter
    ticks = result.tk >= quarter
    if np.any(ticks) and at_limit.shape[0] == result.tk.size:
        held = result.u_held[ticks, 0]
        flips = int(np.sum(np.diff(np.sign(held[held != 0.0])) != 0))
        span = max(float(result.tk[ticks][-1] - result.tk[ticks][0]), 1e-9)
        if float(np.mean(np.any(at_limit[ticks], axis=1))) > 0.2 and flips >= span:
            return "chatter"
    events = [d.get("time", d.get("start", 0.0)) for d in result.meta.get("disturbances", [])]
    last = max([t[0], *[e for e in events if e is not None]])
    if last <= t[0] + 0.5 * (t[-1] - t[0]):
        early = late & (t < t[0] + 0.875 * (t[-1] - t[0]))
        final = late & ~early
        swing = float(np.ptp(x[final, 2])) if np.any(final) else 0.0
        before = float(np.ptp(x[early, 2])) if np.any(early) else 0.0
        # not decaying (it keeps rocking), or still rocking twice the band at the end
        if swing > cycle_band and (swing > 0.7 * before or swing > 2.0 * cycle_band):
            return "limit cycle"
    return "up"


def _rms(signal: np.ndarray, t: np.ndarray) -> float:
    if t.size < 2 or t[-1] == t[0]:
        return float(np.sqrt(np.mean(signal**2)))
    return float(math.sqrt(np.trapezoid(signal**2, t) / (t[-1] - t[0])))


def _estimation(result: SimResult) -> dict[str, list[float] | None]:
    """RMS and peak |x̂ − x| per state, against the state the sensors saw at each t_k."""
    truth = result.diagnostics.get("x_true")
    if truth is None or len(truth) == 0:
        return {"estimation_rms": None, "estimation_peak": None}
    error = result.x_hat - np.asarray(truth)
    return {"estimation_rms": np.sqrt(np.mean(error**2, axis=0)).tolist(),
            "estimation_peak": np.max(np.abs(error), axis=0).tolist()}


def _held_integral(values: np.ndarray, t: np.ndarray) -> float:
    """∫ of a signal held constant from each instant to the next (the last one holds nothing)."""
    return float(np.sum(values[:-1] * np.diff(t)))


def _settling(result: SimResult, outside: np.ndarray) -> float | None:
    if result.fell:
        return None
    t = result.t
    events = [d.get("time", d.get("start", 0.0)) for d in result.meta.get("disturbances", [])]
    start = max([0.0, *[e for e in events if e is not None]])
    if not outside.any():
        return 0.0
    last_out = int(np.flatnonzero(outside)[-1])
    if last_out == t.size - 1:
        return None
    return float(max(0.0, float(t[last_out + 1]) - start))


UNITS = {"gyro": (math.degrees(1.0), "°/s"), "accel_fwd": (1 / G0, "g"),
         "accel_up": (1 / G0, "g")}


def sensor_clipping(run: SimResult) -> dict[str, float]:
    """Seconds each IMU channel spent at its full scale (the reading clipped: what the part
    reports there is its limit, not the motion), for the channels that did."""
    full = run.meta.get("full_scale") or {}
    channels = run.meta.get("channels") or []
    if run.y is None or not full:
        return {}
    y = np.asarray(run.y)[0] if np.ndim(run.y) == 3 else np.asarray(run.y)
    dt = 1.0 / float(run.meta["rate"])
    found = {}
    for i, name in enumerate(channels):
        fs = full.get(name)
        if fs is None or not math.isfinite(fs) or i >= y.shape[1]:
            continue
        at = np.abs(y[:, i]) >= 0.999 * fs
        if at.any():
            found[name] = float(np.count_nonzero(at)) * dt
    return found


def clipping_sentence(run: SimResult) -> str | None:
    """The IMU channels that clipped, in words (None when none did)."""
    found = sensor_clipping(run)
    if not found:
        return None
    full = run.meta["full_scale"]
    parts = []
    for name, seconds in found.items():
        scale, unit = UNITS.get(name, (1.0, ""))
        parts.append(f"{name} at its ±{full[name] * scale:.3g} {unit} full scale for "
                     f"{1e3 * seconds:.0f} ms")
    worst = ""
    if "gyro" in found:
        worst = (f" (the body turned at up to {math.degrees(float(np.abs(run.x[:, 3]).max())):.0f}"
                 " °/s)")
    return ("the IMU clipped — " + "; ".join(parts) + worst + ": there it reports its limit, "
            "not the motion, and the estimate loses track")
