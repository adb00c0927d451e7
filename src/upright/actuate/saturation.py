"""Actuators: what turns the controller's held command into the force on the plant."""

from __future__ import annotations

import numpy as np

from upright._checks import FloatArray, nonnegative, positive
from upright.interfaces import PASS_THROUGH, Bounds, DriveLaw

__all__ = ["ForceNoise", "Ideal", "Saturation"]


class _Static:
    """An actuator whose output is the held command (possibly limited) on every substep."""

    def drive_law(self) -> DriveLaw:
        """The held command is the plant's input."""
        return PASS_THROUGH


class Ideal(_Static):
    """The command is the force: no limit."""

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """No run state."""

    def bounds(self, m: int) -> Bounds:
        """Unbounded."""
        return Bounds.unbounded(m)

    def apply(self, u: FloatArray) -> FloatArray:
        """u itself."""
        return u


class Saturation(_Static):
    """A symmetric force limit |F| ≤ ``max_force`` (N), reported to the controller.

    A static limit: clipping the held command once per tick equals clipping it at every
    physics substep. (A motor's limit falls with speed; that is the DC-motor actuator's job.)
    """

    def __init__(self, max_force: float) -> None:
        self.max_force = positive("max_force", max_force, "N")

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """No run state."""

    def bounds(self, m: int) -> Bounds:
        """±max_force on every input."""
        return Bounds(lower=np.full(m, -self.max_force), upper=np.full(m, self.max_force))

    def apply(self, u: FloatArray) -> FloatArray:
        """The command clipped to ±max_force."""
        return np.minimum(np.maximum(u, -self.max_force), self.max_force)


class ForceNoise(_Static):
    """White force noise of ``sigma`` N, drawn once per control period from the run's generator,
    added to what ``inner`` delivers: the unmodelled forces (ground, cable, torque ripple) the
    Kalman filters' process noise stands for. The controller is told ``inner``'s bounds.
    """

    def __init__(self, sigma: float, inner: Ideal | Saturation | None = None) -> None:
        self.sigma = nonnegative("sigma", sigma, "N")
        self.inner = Ideal() if inner is None else inner
        self._rng: np.random.Generator | None = None

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Take the run's generator."""
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.inner.reset(rng)

    def bounds(self, m: int) -> Bounds:
        """The inner actuator's bounds."""
        return self.inner.bounds(m)

    def apply(self, u: FloatArray) -> FloatArray:
        """inner(u) + σ·n."""
        assert self._rng is not None, "reset() first"
        applied = self.inner.apply(u)
        return applied + self.sigma * self._rng.standard_normal(np.shape(applied))
