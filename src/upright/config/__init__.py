"""config: TOML files to the library's objects — one schema module per concern (tables, real
robot, runtime) and the builder (:mod:`upright.config.build`)."""

from upright.config.build import CONTROLLERS, ESTIMATORS, DesignConfig, load_config, parse_config

__all__ = ["CONTROLLERS", "ESTIMATORS", "DesignConfig", "load_config", "parse_config"]
