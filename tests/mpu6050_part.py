"""An MPU-6050 at rest, modelled from its Product Specification (rev 3.4) and Register Map
(rev 4.2) with no code of upright's: the part samples at 1 kHz with its DLPF on (register 25:
gyro output rate 1 kHz when DLPF_CFG is 1–6), filters through a second-order digital low-pass
of the DLPF setting's bandwidth (scipy's Butterworth at 1 kHz), and the log reads the latest
sample at its own rate (decimation: what the filter leaves above the log's Nyquist folds
down). The white noise is the datasheet's density (0.005 °/s/√Hz, 400 µg/√Hz) over the 1 kHz
sampling's 500 Hz, the bias walks, each axis has a scale error, and the int16 registers round
and saturate at −32768 and +32767 counts (131 LSB/(°/s), 16384 LSB/g). What the identifier
is tested against where its own simulator would only check itself."""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import butter, lfilter

INTERNAL = 1000.0
"""The part's sampling rate with the DLPF on (Hz)."""
DEG = math.pi / 180.0
G = 9.80665
GYRO_DENSITY = 0.005 * DEG  # rad/s/√Hz
ACCEL_DENSITY = 400e-6 * G  # m/s²/√Hz
GYRO_LSB = DEG / 131.0
ACCEL_LSB = G / 16384.0
DLPF_CFG = {260: 0, 184: 1, 94: 2, 44: 3, 21: 4, 10: 5, 5: 6}
"""Register 26 (CONFIG), DLPF_CFG by the accelerometer's bandwidth (Hz): the Register Map's
table (rev 4.2, p. 13)."""
GYRO_FS_SEL = {250: 0, 500: 1, 1000: 2, 2000: 3}
"""Register 27 (GYRO_CONFIG) bits 4:3 by the full scale (°/s), p. 14."""
ACCEL_FS_SEL = {2: 0, 4: 1, 8: 2, 16: 3}
"""Register 28 (ACCEL_CONFIG) bits 4:3 by the full scale (g), p. 15."""


def filtered_noise(rng: np.random.Generator, seconds: float, rate: float, bandwidth: float,
                   density: float) -> np.ndarray:
    """The DLPF's output noise read at ``rate`` Hz (which divides 1 kHz) for ``seconds``."""
    step = round(INTERNAL / rate)
    assert abs(step * rate - INTERNAL) < 1e-9, "the log's rate must divide the part's 1 kHz"
    warm = 2000  # the filter settles before the log starts
    n = int(seconds * INTERNAL) + warm
    white = rng.normal(0.0, density * math.sqrt(INTERNAL / 2.0), n)
    b, a = butter(2, bandwidth, fs=INTERNAL)
    return lfilter(b, a, white)[warm::step][: int(seconds * rate)]


def register(value: np.ndarray, lsb: float) -> np.ndarray:
    """What the int16 register holds, in units: rounded to counts, −32768 … +32767."""
    return np.clip(np.round(value / lsb), -32768, 32767) * lsb


def still_log(rng: np.random.Generator, seconds: float, rate: float, bandwidth: float, *,
              gyro_walk: float = 0.01 * DEG, accel_walk: float = 0.05e-3 * G
              ) -> tuple[np.ndarray, dict[str, float]]:
    """Rows (a_fwd, a_up, gyro) of the part at rest, upright, and the truths: each axis's
    density, bias and walk (the scale errors within the datasheet's ±3%)."""
    t = int(seconds * rate)
    columns, truth = [], {}
    for name, density, walk, lsb, reading in (
            ("accel_fwd", ACCEL_DENSITY, accel_walk, ACCEL_LSB, 0.0),
            ("accel_up", ACCEL_DENSITY, accel_walk, ACCEL_LSB, G),
            ("gyro", GYRO_DENSITY, gyro_walk, GYRO_LSB, 0.0)):
        scale = 1.0 + rng.uniform(-0.03, 0.03)
        bias = rng.normal(0.0, 20 * lsb)
        drift = np.cumsum(rng.normal(0.0, walk / math.sqrt(rate), t))
        noise = filtered_noise(rng, seconds, rate, bandwidth, density)
        columns.append(register(scale * reading + bias + drift + noise, lsb))
        truth[name] = density
        truth[f"{name}_bias"] = scale * reading + bias - reading
        truth[f"{name}_walk"] = walk
    return np.column_stack(columns), truth
