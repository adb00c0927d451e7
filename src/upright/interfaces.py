"""The records and protocols that connect the loop's parts.

:class:`LinearModel` is the linearisation every design function takes; the protocols follow the
loop's order (sense → estimate → control → actuate → plant) and join as they are built.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from upright._checks import FloatArray, finite_array, positive
from upright._codes import DRIVE_LAWS
from upright.errors import ParameterError

__all__ = [
    "SEED_STATE_NAMES",
    "Actuator",
    "Bounds",
    "Controller",
    "Estimator",
    "Kernel",
    "LinearModel",
    "Plant",
    "ReadsChannels",
    "Sensor",
]

SEED_STATE_NAMES = ("x", "x_dot", "theta", "theta_dot")
"""The state order of DESIGN.md: base position, base velocity, tilt, tilt rate."""



@dataclass(frozen=True, eq=False)
class LinearModel:
    """A linear model x' = A x + B u about an operating point (x_eq, u_eq).

    Continuous when ``dt`` is None (x' is the derivative), discrete otherwise (x' is the state one
    sample ``dt`` later). ``x`` and ``u`` are deviations from the operating point.

    Parameters
    ----------
    A : array_like, shape (n, n)
        System matrix.
    B : array_like, shape (n, m)
        Input matrix.
    x_eq : array_like, shape (n,), optional
        The operating point's state (default zeros).
    u_eq : array_like, shape (m,), optional
        The operating point's input (default zeros).
    dt : float or None
        The sample period in seconds of a discrete model, None for a continuous one.
    state_names, input_names : tuple of str, optional
        Names used in reports (default the seed's ``x, x_dot, theta, theta_dot`` when n = 4).

    Examples
    --------
    >>> m = LinearModel(A=[[0.0, 1.0], [0.0, 0.0]], B=[[0.0], [1.0]])
    >>> m.n_states, m.n_inputs, m.is_discrete
    (2, 1, False)
    """

    A: FloatArray
    B: FloatArray
    x_eq: FloatArray = field(default_factory=lambda: np.zeros(0))
    u_eq: FloatArray = field(default_factory=lambda: np.zeros(0))
    dt: float | None = None
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        A = finite_array("A", self.A)
        if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
            raise ParameterError("A", self.A, f"a square (n, n) matrix, got shape {A.shape}")
        n = A.shape[0]
        B = finite_array("B", self.B)
        if B.ndim != 2 or B.shape[0] != n or B.shape[1] == 0:
            raise ParameterError("B", self.B, f"an ({n}, m) matrix, got shape {B.shape}")
        m = B.shape[1]
        x_eq = finite_array("x_eq", self.x_eq) if np.size(self.x_eq) else np.zeros(n)
        u_eq = finite_array("u_eq", self.u_eq) if np.size(self.u_eq) else np.zeros(m)
        if x_eq.shape != (n,):
            raise ParameterError("x_eq", self.x_eq, f"shape ({n},), got shape {x_eq.shape}")
        if u_eq.shape != (m,):
            raise ParameterError("u_eq", self.u_eq, f"shape ({m},), got shape {u_eq.shape}")
        x_eq.setflags(write=False)
        u_eq.setflags(write=False)
        dt = None if self.dt is None else positive("dt", self.dt, "s")
        states = tuple(self.state_names) or _default_names(n, SEED_STATE_NAMES, "x")
        inputs = tuple(self.input_names) or _default_names(m, ("F",), "u")
        if len(states) != n:
            raise ParameterError("state_names", self.state_names, f"{n} names")
        if len(inputs) != m:
            raise ParameterError("input_names", self.input_names, f"{m} names")
        for name, value in (("A", A), ("B", B), ("x_eq", x_eq), ("u_eq", u_eq), ("dt", dt),
                            ("state_names", states), ("input_names", inputs)):
            object.__setattr__(self, name, value)

    @property
    def n_states(self) -> int:
        """n, the number of states."""
        return int(self.A.shape[0])

    @property
    def n_inputs(self) -> int:
        """m, the number of inputs."""
        return int(self.B.shape[1])

    @property
    def is_discrete(self) -> bool:
        """True for a sampled model (``dt`` set)."""
        return self.dt is not None

    def replace(self, **changes: Any) -> LinearModel:
        """A copy with some fields changed."""
        fields = {name: getattr(self, name) for name in
                  ("A", "B", "x_eq", "u_eq", "dt", "state_names", "input_names")}
        fields.update(changes)
        return LinearModel(**fields)


def _default_names(count: int, known: tuple[str, ...], stem: str) -> tuple[str, ...]:
    if count == len(known):
        return known
    return tuple(f"{stem}{i + 1}" for i in range(count))


# -- the loop's protocols, in loop order ------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Bounds:
    """The commands the actuator can deliver this tick: ``lower <= u <= upper`` elementwise.

    Arrays broadcast against the command (shape (m,) or (B, m)); ±inf where unbounded. The
    simulator gives them to the controller every tick, so that a PID can stop its integrator
    while the actuator saturates (anti-windup) and a state feedback can know what it will get.
    """

    lower: FloatArray
    upper: FloatArray

    @staticmethod
    def unbounded(m: int = 1) -> Bounds:
        """No limit on any of ``m`` inputs."""
        return Bounds(lower=np.full(m, -np.inf), upper=np.full(m, np.inf))



@runtime_checkable
class Plant(Protocol):
    """A nonlinear robot x' = f(x, u) with state (x, ẋ, θ, θ̇) and generalised coordinates
    (x, θ): one dynamics source, ``accel``, used by ``dynamics`` and the compiled integrator.
    A plant with more states (the turning robot's six) names them in ``state_names``, its
    inputs in ``input_names`` and what a run's reference holds in ``reference_names``."""

    kernel_kind: int
    """Which compiled ``accel`` the integrator calls (:mod:`upright._codes`)."""
    state_names: tuple[str, ...]
    """The state's entries, in order (the seed's four, or the turning robot's six)."""
    input_names: tuple[str, ...]
    """The inputs' entries: ("F",), ("tau",), ("tau_left", "tau_right")."""
    reference_names: tuple[str, ...]
    """What a run's reference r_k holds (the state's, or speed and yaw rate)."""

    @property
    def kernel_params(self) -> FloatArray: ...

    @property
    def com_height(self) -> float: ...

    @property
    def parameters(self) -> dict[str, float]: ...

    accel: Callable[..., tuple[Any, ...]]
    """(p, v, θ, θ̇, F, Q_x, Q_θ) -> (ẍ, θ̈), a plain function numba can compile (the turning
    robot's also takes ψ̇ and the two torques and gives ψ̈)."""

    def dynamics(self, x: Any, u: Any, w: Any = None) -> FloatArray: ...

    def linearize(self) -> LinearModel: ...


@runtime_checkable
class Sensor(Protocol):
    """What the robot measures: ``reset(rng)`` draws the per-run errors and returns the run's
    state, ``sample`` gives the measurement vector at time t from the true state, its
    derivative and gravity (nan where a channel has no value), advancing that state;
    ``channels`` names the entries. The sensor itself is a description: it does not change."""

    @property
    def channels(self) -> tuple[str, ...]: ...

    def reset(self, rng: Any) -> Any: ...

    def sample(self, t: float, x: FloatArray, xdot: FloatArray, g: float, dt: float,
               rng: Any, state: Any) -> FloatArray: ...


@runtime_checkable
class ReadsChannels(Protocol):
    """An estimator that says which measurement channels it reads, in order."""

    @property
    def channels(self) -> tuple[str, ...]: ...


@runtime_checkable
class Estimator(Protocol):
    """From measurements to x̂ = [x, ẋ, θ, θ̇]: ``reset(x0)``, then ``step(y, u, dt)`` with the
    force the controller believes acted over the last period."""

    def reset(self, x0: FloatArray) -> None: ...

    def step(self, y: FloatArray, u: float, dt: float) -> FloatArray: ...


@runtime_checkable
class Controller(Protocol):
    """A digital controller: told ``dt`` each tick, never reads a clock.

    ``step`` receives the estimate x̂_k (shape (..., n)), the period and the actuator's bounds,
    and returns the command u_k (shape (..., m)). ``reset`` returns it to its initial state.
    When the run has a reference state r_k (``simulate(..., reference=)``, the runtime's
    ``reference``), the tick passes it as ``step``'s fourth argument ``r`` (shape (n,)); a
    controller written without one runs every run that has none.
    """

    def reset(self) -> None: ...

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds,
             r: FloatArray | None = None) -> FloatArray: ...


# -- what some blocks can do besides their step: declared capabilities, checked once per run --
@runtime_checkable
class Kernel(Protocol):
    """A block the compiled engines run (a law, a wrapper, a tilt filter): its code, its
    parameters frozen for a run, and its run state at the start, as flat float arrays. The
    engine owns the state while it runs; the block gives these and takes its state back
    (``restore``, where it keeps one between runs)."""

    kind: int

    def params(self) -> Any: ...

    def initial_state(self) -> Any: ...


@runtime_checkable
class BelievesInput(Protocol):
    """A controller that knows what its command gives (a PWM mapper: the torque of a duty at
    the present speed); the estimator is told that. Without it the estimator is told the
    command limited to the actuator's bounds."""

    def expected_input(self, u: float) -> float: ...


@runtime_checkable
class ReadsBattery(Protocol):
    """A controller that takes each tick's battery-voltage reading (V) before its step."""

    def measure(self, battery_voltage: float) -> None: ...


@runtime_checkable
class HasBattery(Protocol):
    """An actuator (or a robot) whose battery a voltage divider reads (V)."""

    def battery_voltage(self) -> float: ...


@runtime_checkable
class SagsUnderLoad(Protocol):
    """A drive whose battery sags under the motors' current: what its monitor reads at the
    terminals while the motors run at ``duties`` and output ``speeds`` (rad/s), on wheels of
    ``wheel_radius`` (m)."""

    wheel_radius: float

    def terminal_voltage(self, duties: Any, speeds: Any) -> float: ...


@runtime_checkable
class ReadsTerminal(Protocol):
    """A backend that reads its battery at the terminals (the sag in it: what a log's
    ``battery`` column holds); None without a battery."""

    def battery_terminal(self) -> float | None: ...


@runtime_checkable
class TimesOut(Protocol):
    """A live command source that goes quiet: ``timed_out`` once no command came within its
    timeout (the robot is then told to stop)."""

    timed_out: bool


@runtime_checkable
class Guarded(Protocol):
    """A safety layer: its trips and re-arms (time, kind, reason), and whether the motors are
    held off now."""

    events: list[Any]
    tripped: bool


@runtime_checkable
class Wrapper(Protocol):
    """A block around another controller (a safety layer, a PWM mapper)."""

    inner: Any


@runtime_checkable
class Designed(Protocol):
    """A controller designed for a sampling period (``dt``; None: continuous)."""

    dt: float | None


@runtime_checkable
class Diagnosed(Protocol):
    """An estimator with per-step records (innovation, NIS, covariance, full state) and
    counters of what it skipped."""

    def diagnostics(self) -> dict[str, Any]: ...

    @property
    def counters(self) -> Any: ...


def innermost(controller: Any) -> Any:
    """The control law under every wrapper (safety layer, PWM mapper)."""
    while isinstance(controller, Wrapper):
        controller = controller.inner
    return controller


def design_dt(controller: Any) -> float | None:
    """The sampling period the law under the wrappers was designed for, or None."""
    law = innermost(controller)
    return law.dt if isinstance(law, Designed) else None


@dataclass(frozen=True, eq=False)
class DriveLaw:
    """How the held command becomes the plant's input at every RK4 stage of a tick.

    ``kind`` 0: the command is the input (a force, or a torque), the same on every stage;
    ``kind`` 1: DC motors on a battery, the command a PWM duty whose torque falls with the
    wheels' speed (:func:`~upright.actuate.motors.motor_torque` with ``q``; q[9] the wheel radius).
    The compiled integrator evaluates the law by its kind (:mod:`upright.plants.integrate`)."""

    kind: int = 0
    q: FloatArray = field(default_factory=lambda: np.zeros(1))

    @property
    def input(self) -> str:
        """What the command is: ``"force"`` or ``"duty"`` (the law's row of
        :data:`upright._codes.DRIVE_LAWS`)."""
        return DRIVE_LAWS[self.kind][1]


PASS_THROUGH = DriveLaw()
"""The drive law of a static actuator."""


@runtime_checkable
class Actuator(Protocol):
    """Turns the held command into what acts on the plant, and says what it can deliver.
    ``reset`` receives the run's random generator (for actuators with noise); ``drive_law``
    says how the held command acts at every physics stage."""

    def reset(self, rng: Any = None) -> None: ...

    def bounds(self, m: int) -> Bounds: ...

    def apply(self, u: FloatArray) -> FloatArray: ...

    def drive_law(self) -> DriveLaw: ...


@runtime_checkable
class Backend(Protocol):
    """The plant side of the loop, as the tick sees it: the simulated robot
    (:class:`~upright.sim.plant.SimulatedPlant`) or the hardware
    (:class:`~upright.runtime.hal.HardwareBackend`)."""

    channels: tuple[str, ...]
    names: tuple[str, ...]
    """The state's entries the runtime sizes its loop by (the robot's ``state_names``)."""
    m: int
    """The commands a tick: 1, or 2 for the robot that turns."""
    reference_names: tuple[str, ...]
    """What the reference r_k holds."""

    def start(self) -> None:
        """Power up: configure and calibrate the sensors, motors off."""
        ...

    def sense(self, k: int) -> FloatArray:
        """The measurements of tick k (nan for a channel that did not answer)."""
        ...

    def bounds(self) -> Bounds:
        """What the command may be."""
        ...

    def battery_voltage(self) -> float | None:
        """The battery's voltage (V), or None without a monitor."""
        ...

    def actuate(self, k: int, command: FloatArray) -> FloatArray:
        """Apply the command (shape (B, 1)) of tick k over its period; returns what was
        applied."""
        ...

    def stop_motors(self) -> None:
        """Motors off, at once, from any thread; later commands are ignored."""
        ...

    def health(self) -> str | None:
        """None while the robot can go on, else why it cannot (a simulated fall)."""
        ...
