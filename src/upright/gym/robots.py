"""The robot an environment's episode runs: the config's, or one drawn from its ``[robust]``
table (domain randomisation), built by the library's own config functions so that a drawn
robot is exactly Monte Carlo sample ``index`` of ``upright robust``."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from upright.config.parse import parse_config, plant_config
from upright.errors import ConfigError, ParameterError

__all__ = ["EpisodeRobot", "Source", "no_render", "sensor_ranges"]

Source = str | Path | dict[str, Any] | None
"""A config: a TOML file's path, its parsed tables, or None for ``upright init --robot``'s."""


def _document(config: Source, robot: str) -> tuple[dict[str, Any], str]:
    if config is None:
        from upright.app.template import config_template

        return tomllib.loads(config_template(robot)), f"upright init --robot {robot}"  # type: ignore[arg-type]  # checked by the caller
    if isinstance(config, dict):
        return config, "config"
    path = Path(config)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8")), str(path)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise ConfigError(f"{path}: cannot read: {error}") from None


def sensor_ranges(sensors: Any, channels: tuple[str, ...]) -> np.ndarray:
    """Each channel's largest magnitude: the IMU's full scale for its accelerometer's and
    gyro's channels, unbounded for the encoders' angles."""
    suite = getattr(sensors, "planar", sensors)  # the turning robot's: its IMU's suite
    fs = suite.imu_params[2]  # (a_fwd, a_up, gyro)
    return np.array([fs[0] if name.startswith("accel") else fs[2] if name.startswith("gyro")
                     else np.inf for name in channels])


def no_render(render_mode: str | None) -> None:
    """The environments draw nothing yet: any render mode but None is refused."""
    if render_mode is not None:
        raise ParameterError("render_mode", render_mode, "None (no rendering yet)")


@dataclass(frozen=True)
class _Parts:
    robot: Any
    actuator: Any
    sensors: Any
    seed: int


class EpisodeRobot:
    """The config's robot and, with ``randomise``, a fresh draw of its ``[robust]`` table's
    parameters for every episode.

    ``turning`` says which robot the environment expects (the config must describe it)."""

    def __init__(self, config: Source, *, turning: bool, randomise: bool,
                 tilt_limit_deg: float) -> None:
        data, source = _document(config, "turning" if turning else "hobby")
        self.design = parse_config(data, source=source)
        if bool(self.design.turning) != turning:
            want = "the robot that turns (a [wheeled_robot] with track_width)" if turning \
                else "a two-wheeler ([wheeled_robot] without track_width)"
            raise ConfigError(f"{source}: this environment runs {want}")
        if self.design.drive is None:
            raise ConfigError(f"{source}: the environment's actions are the motors' duties: "
                              "the config needs a [wheeled_robot] with its motors")
        if isinstance(tilt_limit_deg, bool) or not 0 < float(tilt_limit_deg) <= 90:
            raise ParameterError("tilt_limit_deg", tilt_limit_deg, "an angle in (0, 90] (°)")
        self.tilt_limit = math.radians(float(tilt_limit_deg))
        scenario = self.design.scenario
        assert scenario is not None
        self.scenario = scenario
        self.rate, self.substeps = float(scenario.rate), int(scenario.substeps)
        self.dt = 1.0 / self.rate
        self.steps = max(1, round(scenario.duration * self.rate))
        """An episode's control periods (the scenario's duration)."""
        self.study: Any = None
        if randomise:
            from upright.robust.monte_carlo import Study

            if "robust" not in data:
                raise ConfigError(f"{source}: randomise=True draws the robot from the "
                                  "config's [robust] table, and it has none")
            self.study = Study.from_data(data, source=source)
        suite = self.design.sensors(default=True)
        assert suite is not None
        self.nominal = _Parts(self.design.robot, self.design.actuator, suite, 0)
        self.channels: tuple[str, ...] = tuple(suite.channels)
        self.ranges = sensor_ranges(suite, self.channels)
        """Each channel's largest magnitude (the observation space's bounds)."""

    def draw(self, rng: np.random.Generator) -> tuple[_Parts, int | None]:
        """This episode's robot and the Monte Carlo sample it is (None: the nominal robot);
        its seed drawn from ``rng`` (the environment's generator)."""
        seed = int(rng.integers(2**63 - 1))
        if self.study is None:
            return _Parts(self.nominal.robot, self.nominal.actuator, self.nominal.sensors,
                          seed), None
        index = int(rng.integers(2**31))
        data, _, _ = self.study.document(index)
        truth = plant_config(data, self.design, source=f"sample {index}")
        suite = truth.sensors(default=True)
        return _Parts(truth.robot, truth.actuator, suite, seed), index
