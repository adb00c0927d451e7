"""The config's public names under their first path: a config is read by
:mod:`upright.config.parse` into a :class:`~upright.config.setup.DesignConfig`
(:mod:`upright.config.setup`), within :mod:`upright.config.limits`, its problems worded by
:mod:`upright.config.messages`. ``from upright.config.build import DesignConfig`` (and the
other names here) keeps working."""

from __future__ import annotations

from upright.config.limits import MAX_ROWS, MAX_STEPS, MAX_TICKS, turning_weights, work_problems
from upright.config.parse import derived_tables, load_config, parse_config, plant_config
from upright.config.setup import CONTROLLERS, MAX_FORCE_SIGMA, TURNING_CONTROLLERS, DesignConfig
from upright.config.tables import ESTIMATORS

__all__ = ["CONTROLLERS", "ESTIMATORS", "MAX_FORCE_SIGMA", "MAX_ROWS", "MAX_STEPS", "MAX_TICKS",
           "TURNING_CONTROLLERS", "DesignConfig", "derived_tables", "load_config",
           "parse_config", "plant_config", "turning_weights", "work_problems"]
