"""The simulated robot behind the runtime: hardware-in-the-loop without hardware.

It is the simulator's plant, stepped one control period at a time by the runtime: the same
compiled RK4 kernels and disturbance tables as :func:`upright.simulate`, the same sensor sampler
and the same random generator, drawn in the same order. On a virtual clock a run through the
runtime is therefore the simulator's run, to the last bit; on the real clock it runs in real time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from numpy.typing import ArrayLike

from upright._checks import positive
from upright.actuate.saturation import Ideal
from upright.errors import ParameterError
from upright.interfaces import Actuator, Plant
from upright.plants.disturbances import Disturbance
from upright.sense.sensors import SensorSuite
from upright.sense.turning import Sensors, TurningSensors
from upright.sim.plant import SimulatedPlant
from upright.sim.simulate import _check_disturbance, _state_names, _x0

__all__ = ["SimulatedBackend"]


class SimulatedBackend(SimulatedPlant):
    """A simulated robot that the runtime senses and drives tick by tick: the simulator's own
    plant side (:class:`~upright.sim.plant.SimulatedPlant`), for one robot.

    Parameters are those of :func:`upright.simulate` (``sensors`` None: the true state is
    measured, and the runtime runs without an estimator); ``duration`` bounds the disturbance
    tables.
    """

    def __init__(self, robot: Plant, sensors: Sensors | None, *, x0: ArrayLike, rate: float,
                 duration: float, substeps: int = 10, actuator: Actuator | None = None,
                 disturbances: Sequence[Disturbance] = (), seed: int | None = None,
                 tilt_limit: float | None = math.pi / 2) -> None:
        if sensors is not None and not isinstance(sensors, SensorSuite | TurningSensors):
            raise ParameterError("sensors", sensors, "a SensorSuite, TurningSensors for the "
                                 "turning robot, or None: the true state")
        self.robot = robot
        self.x0 = _x0(x0, batch=False, names=_state_names(robot))
        self.rate = positive("rate", rate, "Hz")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ParameterError("substeps", substeps, "an integer >= 1")
        for d in disturbances:
            _check_disturbance(d, duration, 1)
        floor = math.inf if tilt_limit is None else positive("tilt_limit", tilt_limit, "rad")
        if sensors is not None:
            sensors.check_rate(self.rate)
        super().__init__([robot], self.x0[None], dt=1.0 / self.rate, substeps=substeps,
                         floor=floor, actuator=Ideal() if actuator is None else actuator,
                         disturbances=disturbances, sensors=sensors, seed=seed)
        self.warm_up()
