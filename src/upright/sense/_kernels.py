"""The sensors' sampling, compiled (cached on disk): the one IMU and encoder model that the
Python sampler (:meth:`upright.sense.sensors.SensorSuite.sample`) and the compiled loop share.

The IMU at height h along the body reads a_fwd = ẍ cos θ − h θ̈ + g sin θ,
a_up = −ẍ sin θ − h θ̇² + g cos θ and θ̇ (DESIGN.md); each channel's bias walks, then scale,
bias, noise (the DLPF's: :func:`upright.sense.dlpf.innovations`, one normal a tick), clip and
LSB apply; the clip is the int16 register's, −full_scale to full_scale − LSB. The encoder reads
x/r + θ on a motor shaft (``ENC_MOTOR``: the wheel's rotation relative to the body) or x on a
rail (``ENC_RAIL``), rounded to its counts.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

import upright._cache  # noqa: F401  (numba's stamps: before the kernels below)
from upright._codes import ENC_NONE, ENC_RAIL

__all__ = ["sample_imu_encoder"]


@numba.njit(cache=True)
def sample_imu_encoder(x: Any, xdd: float, thdd: float, g: float, h: float, scale: Any,
                       bias: Any, walk: Any, dlpf: Any, full_scale: Any, lsb: Any,
                       normals: Any, root_dt: float, encoder: Any, y: Any, noise: Any) -> None:
    """The three IMU channels into y[:3] (normals: 3 for the bias walks, then 3 for the
    noise; ``dlpf`` the rows Φ₀₀, Φ₀₁, Φ₁₀, Φ₁₁, K₀, K₁, C₀, C₁, σ_e of each axis's filtered
    noise in innovations form, ``noise`` its predicted state, two rows, advanced), and the
    encoder into y[3] when ``encoder`` = [kind, wheel radius, step] has a kind other than
    ENC_NONE."""
    theta, omega = x[2], x[3]
    s, c = math.sin(theta), math.cos(theta)
    ideal = np.empty(3)
    ideal[0] = xdd * c - h * thdd + g * s
    ideal[1] = -xdd * s - h * omega * omega + g * c
    ideal[2] = omega
    for i in range(3):
        bias[i] += walk[i] * root_dt * normals[i]
        e = dlpf[8, i] * normals[3 + i]  # the DLPF's noise, read from its innovations form
        x0, x1 = noise[0, i], noise[1, i]
        n = dlpf[6, i] * x0 + dlpf[7, i] * x1 + e
        noise[0, i] = dlpf[0, i] * x0 + dlpf[1, i] * x1 + dlpf[4, i] * e
        noise[1, i] = dlpf[2, i] * x0 + dlpf[3, i] * x1 + dlpf[5, i] * e
        value = scale[i] * ideal[i] + bias[i] + n
        value = min(max(value, -full_scale[i]), full_scale[i] - lsb[i])
        if lsb[i] > 0:
            value = math.floor(value / lsb[i] + 0.5) * lsb[i]
        y[i] = value
    kind, radius, step = int(encoder[0]), encoder[1], encoder[2]
    if kind != ENC_NONE:
        reading = x[0] if kind == ENC_RAIL else x[0] / radius + x[2]
        y[3] = math.floor(reading / step + 0.5) * step
