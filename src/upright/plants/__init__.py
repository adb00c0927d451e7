"""The plants: nonlinear robots x' = f(x, u) and their linearisations."""

from upright.plants.diffdrive import DiffDriveRobot
from upright.plants.robot import Robot
from upright.plants.wheeled import WheeledRobot

__all__ = ["DiffDriveRobot", "Robot", "WheeledRobot"]
