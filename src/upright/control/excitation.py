"""A small excitation added to a controller's command, so that a closed-loop log identifies the
robot (issue 14's balancing experiment): the loop alone holds the robot so still that its
data says little about the plant.

The signal is a pseudo-random binary sequence: ±``amplitude`` (in the command's unit: duty
behind the PWM mapper), switching sign with probability ``switch`` at each tick — white up to
about rate·switch/2π, so it shakes the slow position mode and the fast tilt mode alike. It is
drawn from its own seed when the run starts, so the same seed gives the same sequence.
"""

from __future__ import annotations

import numpy as np

from upright._checks import FloatArray, positive
from upright.errors import ParameterError
from upright.interfaces import BelievesInput, Bounds, Controller, ReadsBattery

__all__ = ["Excited", "excited"]


def excited(inner: Controller, *, amplitude: float, switch: float = 0.2, seed: int = 0
            ) -> Excited:
    """``inner`` with the excitation added to its command: an :class:`Excited` that also
    says what the command gives and reads the battery where ``inner`` does (a PWM mapper),
    so the estimator is told the whole command and the mapper its battery."""
    kind = _KINDS[isinstance(inner, BelievesInput), isinstance(inner, ReadsBattery)]
    return kind(inner, amplitude=amplitude, switch=switch, seed=seed)


class Excited:
    """``inner``'s command plus the excitation (:func:`excited` makes the one that keeps
    ``inner``'s capabilities)."""

    def __init__(self, inner: Controller, *, amplitude: float, switch: float = 0.2,
                 seed: int = 0) -> None:
        self.inner = inner
        self.amplitude = positive("amplitude", amplitude)
        if not (isinstance(switch, int | float) and 0.0 < switch <= 1.0):
            raise ParameterError("switch", switch, "a probability in (0, 1]")
        self.switch, self.seed = float(switch), int(seed)
        self.reset()

    def reset(self) -> None:
        """The sequence from its start."""
        self.inner.reset()
        self._rng = np.random.default_rng(self.seed)
        self._sign = 1.0
        self.excitation: list[float] = []

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds,
             r: FloatArray | None = None) -> FloatArray:
        """The inner's command plus this tick's ±amplitude, within the bounds."""
        u = np.asarray(self.inner.step(x_hat, dt, bounds) if r is None
                       else self.inner.step(x_hat, dt, bounds, r), dtype=np.float64)
        if self._rng.random() < self.switch:
            self._sign = -self._sign
        e = self._sign * self.amplitude
        self.excitation.append(e)
        return np.asarray(np.clip(u + e, bounds.lower, bounds.upper))


class _Believing(Excited):
    def expected_input(self, u: float) -> float:
        """What ``inner`` says the command gives (its own and the excitation's together)."""
        return float(self.inner.expected_input(u))  # type: ignore[attr-defined]  # BelievesInput


class _Reading(Excited):
    def measure(self, battery_voltage: float) -> None:
        """The battery's reading, to ``inner``."""
        self.inner.measure(battery_voltage)  # type: ignore[attr-defined]  # ReadsBattery


class _Mapped(_Believing, _Reading):
    """Around a PWM mapper: what the duty gives, and the battery it reads."""


_KINDS: dict[tuple[bool, bool], type[Excited]] = {
    (False, False): Excited, (True, False): _Believing, (False, True): _Reading,
    (True, True): _Mapped}
