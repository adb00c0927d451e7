"""Gymnasium environments of upright's robots (the ``gym`` extra: ``pip install
'upright[gym]'``). Importing this module registers them:

- ``upright/Balance-v0``: the two-wheeler (:class:`~upright.gym.envs.BalanceEnv`), with a
  native vector environment (:class:`~upright.gym.vector.BalanceVectorEnv`:
  ``gymnasium.make_vec("upright/Balance-v0", num_envs=N,
  vectorization_mode="vector_entry_point")``);
- ``upright/Drive-v0``: the robot that turns, to a speed and yaw-rate goal
  (:class:`~upright.gym.envs.DriveEnv`).

Their observations, actions, rewards and terminations are in :mod:`upright.gym.envs`."""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

__all__ = ["BALANCE", "DRIVE"]

BALANCE, DRIVE = "upright/Balance-v0", "upright/Drive-v0"

if BALANCE not in registry:
    register(BALANCE, entry_point="upright.gym.envs:BalanceEnv",
             vector_entry_point="upright.gym.vector:BalanceVectorEnv")
if DRIVE not in registry:
    register(DRIVE, entry_point="upright.gym.envs:DriveEnv")
