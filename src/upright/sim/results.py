"""The record of a run: what the robot did (physics grid) and what the controller saw and
asked for (control grid), with save/load and CSV export."""

from __future__ import annotations

import json
import math
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from upright._checks import FloatArray
from upright.errors import ConfigError

__all__ = ["SimResult"]

STATE_COLUMNS = ("x", "x_dot", "theta", "theta_dot")
_ARRAYS = ("t", "x", "u", "tk", "x_hat", "u_cmd", "u_held", "fell", "fell_at")


@dataclass(frozen=True, eq=False)
class SimResult:
    """One run (arrays without a batch axis) or a batch (a leading axis of B robots).

    Attributes
    ----------
    t : ndarray (Np,)
        Physics instants j·h, h = dt/substeps, from 0 to the end (or the stop).
    x : ndarray (..., Np, 4)
        The true state at each physics instant.
    u : ndarray (..., Np, 1)
        The force acting on the plant from each instant to the next (the last repeats).
    tk : ndarray (N,)
        Control instants k·dt.
    x_hat : ndarray (..., N, 4)
        What the controller saw at t_k.
    u_cmd : ndarray (..., N, 1)
        What it commanded at t_k.
    u_held : ndarray (..., N, 1)
        What the actuator delivered over [t_k, t_k+1) (after the delay and the limit).
    fell : bool or ndarray (B,)
        The body reached the floor (|θ| ≥ the tilt limit).
    fell_at : float or None, or ndarray (B,)
        When it did (s); None (single) or nan (batch) if it did not.
    status, reason : str or tuple of str
        ``"completed"``, ``"fell"`` or ``"diverged"``, and a sentence saying when and why.
    meta : dict
        rate, substeps, duration, label, force limit, disturbances, robot parameters, seed;
        with sensors, ``channels`` names the columns of ``y``.
    y : ndarray (..., N, ny)
        The measurements at each t_k (nan where a sensor gave nothing); empty without sensors.
    diagnostics : dict of ndarray
        The estimator's per-step records (``innovation``, ``nis``, ``P_diag``, ``z``) and its
        counters of skipped measurements (``count_nonfinite``, ``count_gated``, ...).
    r : ndarray (N, 4)
        The reference state given to the controller at each t_k; empty (0, 4) when the run
        had none (the controller's own reference, the upright origin for state feedback).
        The turning robot's is its commands, (N, 2) [speed, yaw_rate].
    pose : ndarray (..., Np, 2)
        The turning robot's position (X, Y) on the floor (m) at the instants of ``x``,
        integrated with its state; empty for the other plants.
    """

    t: FloatArray
    x: FloatArray
    u: FloatArray
    tk: FloatArray
    x_hat: FloatArray
    u_cmd: FloatArray
    u_held: FloatArray
    fell: Any
    fell_at: Any
    status: Any
    reason: Any
    meta: dict[str, Any] = field(default_factory=dict)
    y: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    diagnostics: dict[str, Any] = field(default_factory=dict)
    r: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    pose: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def is_batch(self) -> bool:
        """True for a batch of robots."""
        return bool(self.x.ndim == 3)

    @property
    def dt(self) -> float:
        """The control period (s)."""
        return 1.0 / float(self.meta["rate"])

    @property
    def label(self) -> str:
        """The name to show in legends."""
        return str(self.meta.get("label", "run"))

    def robot(self, i: int) -> SimResult:
        """Robot ``i`` of a batch as a single-run result (full length; a fallen robot's state
        is frozen after its fall)."""
        if not self.is_batch:
            raise ValueError("robot(i) takes a robot out of a batch; this is a single run")
        fell_at = float(self.fell_at[i])
        y = self.y[i] if self.y.ndim == 3 else self.y
        return SimResult(t=self.t, x=self.x[i], u=self.u[i], tk=self.tk, x_hat=self.x_hat[i],
                         u_cmd=self.u_cmd[i], u_held=self.u_held[i], fell=bool(self.fell[i]),
                         fell_at=None if math.isnan(fell_at) else fell_at,
                         status=self.status[i], reason=self.reason[i], meta=dict(self.meta),
                         y=y, diagnostics=self.diagnostics, r=self.r,
                         pose=self.pose[i] if self.pose.ndim == 3 else self.pose)

    # -- files --------------------------------------------------------------------------------
    def to_csv(self, path: str | Path) -> Path:
        """The physics grid as CSV: t, x, x_dot, theta, theta_dot, u (a batch adds `robot`;
        a plant with other states or several inputs has its own names, ``meta["states"]`` and
        ``meta["inputs"]``)."""
        path = Path(path)
        states = self.meta.get("states", STATE_COLUMNS)
        inputs = self.meta.get("inputs", ("u",)) if self.u.shape[-1] > 1 else ("u",)
        header = ["t", *states, *inputs]
        if self.is_batch:
            B, Np = self.x.shape[0], self.t.size
            table = np.column_stack([
                np.repeat(np.arange(B), Np), np.tile(self.t, B),
                self.x.reshape(B * Np, -1), self.u.reshape(B * Np, -1)])
            header = ["robot", *header]
        else:
            table = np.column_stack([self.t, self.x, self.u])
        row = ",".join(["%.10g"] * table.shape[1]) + "\n"
        text = ",".join(header) + "\n" + (row * table.shape[0]) % tuple(table.ravel().tolist())
        _write(path, lambda f: f.write(text.encode()))  # one format call: savetxt's per-row loop
        # took twice as long
        return path

    def save(self, path: str | Path) -> Path:
        """Everything, losslessly, as an ``.npz``; :meth:`load` reads it back. Not compressed:
        compression took 0.11 s of a 10 s run's command and saved 30% of 2 MB."""
        path = Path(path)
        arrays = {name: np.asarray(getattr(self, name)) for name in _ARRAYS
                  if name not in ("fell", "fell_at")}
        arrays["fell"] = np.asarray(self.fell, dtype=bool)
        arrays["y"] = np.asarray(self.y)
        arrays["r"] = np.asarray(self.r)
        arrays["pose"] = np.asarray(self.pose)
        for name, value in self.diagnostics.items():
            arrays[f"diag_{name}"] = np.asarray(value)
        arrays["fell_at"] = np.asarray(np.nan if self.fell_at is None else self.fell_at,
                                       dtype=np.float64)
        header = {"status": self.status, "reason": self.reason, "meta": self.meta,
                  "format": "upright-run-1"}
        arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
        _write(path, lambda f: np.savez(f, **arrays))  # type: ignore[arg-type]  # numpy's stub reads **arrays as allow_pickle
        return path

    @classmethod
    def load(cls, path: str | Path) -> SimResult:
        """Read a run written by :meth:`save`."""
        path = Path(path)
        try:
            return cls._load(path)
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such file") from None
        except (OSError, ValueError, KeyError, EOFError, TypeError, IndexError,
                zipfile.BadZipFile, zlib.error):  # cut short, damaged, or not one of ours
            raise ConfigError(f"{path}: not an upright run file, or a damaged one (a .npz "
                              "written by simulate or compare, or a telemetry log written by "
                              "run)") from None

    @classmethod
    def _load(cls, path: Path) -> SimResult:
        with open(path, "rb") as file, np.load(file, allow_pickle=False) as data:
            header = json.loads(bytes(data["header"]).decode())
            arrays = {name: data[name] for name in _ARRAYS}
            y = data["y"] if "y" in data.files else np.zeros((0, 0))
            r = data["r"] if "r" in data.files else np.zeros((0, 4))
            pose = data["pose"] if "pose" in data.files else np.zeros((0, 2))
            diagnostics = {name[5:]: data[name] for name in data.files
                           if name.startswith("diag_")}
        batch = arrays["x"].ndim == 3
        fell_at: Any = arrays["fell_at"]
        if not batch:
            value = float(fell_at)
            fell_at = None if math.isnan(value) else value
        status, reason = header["status"], header["reason"]
        if batch:
            status, reason = tuple(status), tuple(reason)
        return cls(t=arrays["t"], x=arrays["x"], u=arrays["u"], tk=arrays["tk"],
                   x_hat=arrays["x_hat"], u_cmd=arrays["u_cmd"], u_held=arrays["u_held"],
                   fell=arrays["fell"] if batch else bool(arrays["fell"]), fell_at=fell_at,
                   status=status, reason=reason, meta=header["meta"], y=y,
                   diagnostics=diagnostics, r=r, pose=pose)


def _write(path: Path, writer: Any) -> None:
    try:
        with path.open("wb") as handle:
            writer(handle)
    except OSError as error:
        raise ConfigError(f"{path}: cannot write: {error.strerror or error}") from None
