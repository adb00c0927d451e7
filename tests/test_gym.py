"""upright's Gymnasium environments: Gymnasium's own checker, the vector environment equal
to its single environments bit for bit (autoreset included), the episode robots of
domain randomisation equal to ``upright robust``'s samples, and a real unstable robot (the
LQR on the duty keeps it up through the push; no action lets it fall)."""

from __future__ import annotations

import tomllib
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import upright.gym  # registers the environments (and names them)
from upright import ConfigError, ParameterError, lqr
from upright.actuate.pwm import duty_model
from upright.app.template import config_template
from upright.gym.envs import BalanceEnv, DriveEnv
from upright.gym.vector import BalanceVectorEnv

HOBBY = tomllib.loads(config_template("hobby"))


def _checked(env: gym.Env) -> list[str]:  # type: ignore[type-arg]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    return [str(w.message) for w in caught]


@pytest.mark.parametrize("name", [upright.gym.BALANCE, upright.gym.DRIVE])
def test_gymnasiums_checker_passes_both_environments(name: str) -> None:
    """Its only remarks: the encoders' angles are unbounded (a wheel turns without end)."""
    env = gym.make(name).unwrapped
    remarks = _checked(env)
    assert all("infinity" in r for r in remarks), remarks
    unbounded = [c for c, high in zip(env.channels, env.observation_space.high, strict=False)
                 if np.isinf(high)]
    assert unbounded and all(c.startswith("encoder") for c in unbounded)


def _duty_gain(env: BalanceEnv | BalanceVectorEnv) -> np.ndarray:
    d = env.source.design
    model = duty_model(d.robot, d.drive.motor, d.drive.battery.open_circuit, d.drive.motors)
    return np.asarray(lqr(model, [1000, 1, 10, 1], 1.0).K)


def test_the_robot_is_unstable_and_the_lqr_on_its_duty_keeps_it_up_through_the_push() -> None:
    """upright init's hobby robot starts at 0.1 rad and is pushed 0.3 N·s at 5 s: held at zero
    duty it falls past 30° within a second; under u = −K x (the duty LQR, on the true state)
    it stands the full 10 s, its reward near 1 a step."""
    env = BalanceEnv()
    env.reset(seed=3)
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(np.zeros(1))
        if terminated:
            break
    assert terminated and not truncated and 0.1 < info["t"] < 1.0
    K = _duty_gain(env)
    _, info = env.reset(seed=3)
    total, steps = 0.0, 0
    while True:
        _, reward, terminated, truncated, info = env.step(-(K @ info["state"]))
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == env.steps == 2000
    assert 0.95 < total / steps <= 1.0


@pytest.mark.parametrize("randomise", [False, True])
def test_the_vector_env_is_its_single_envs_bit_for_bit_through_autoreset(
        randomise: bool) -> None:
    """Env i of the vector env seeded s is BalanceEnv seeded s + i: the same observations,
    rewards and flags at every step, through episodes that end and restart (NEXT_STEP:
    the step after the end gives the new episode's first reading, reward 0)."""
    N, steps = 3, 300
    vec = BalanceVectorEnv(N, HOBBY, randomise=randomise)
    singles = [BalanceEnv(HOBBY, randomise=randomise) for _ in range(N)]
    obs, infos = vec.reset(seed=11)
    firsts = [env.reset(seed=11 + i) for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.array([o for o, _ in firsts]))
    rng = np.random.default_rng(0)
    ended = [False] * N
    ends = restarts = 0
    K = _duty_gain(singles[0])
    weak = np.array([[0.0], [0.2], [1.0]])  # env 0 falls again and again, env 2 stands
    for _ in range(steps):
        actions = -weak * (infos["state"] @ K.T) + rng.normal(0.0, 0.3, (N, 1))
        obs, rewards, terms, truncs, infos = vec.step(actions)
        for i, env in enumerate(singles):
            if ended[i]:
                o, _ = env.reset()
                r, te, tr = 0.0, False, False
                restarts += 1
            else:
                o, r, te, tr, _ = env.step(actions[i])
            ended[i] = te or tr
            ends += ended[i]
            np.testing.assert_array_equal(o, obs[i])
            assert (r, te, tr) == (rewards[i], terms[i], truncs[i])
    assert ends >= 3 and restarts >= 3
    if randomise:
        assert len(set(infos["sample"])) == N  # each env its own robot


def test_a_randomised_episode_is_upright_robusts_sample_of_that_index() -> None:
    from upright.config.parse import plant_config
    from upright.robust.monte_carlo import Study

    env = BalanceEnv(HOBBY, randomise=True)
    study = Study.from_data(HOBBY)
    masses = set()
    for seed in range(4):
        _, info = env.reset(seed=seed)
        data, values, _ = study.document(info["sample"])
        truth = plant_config(data, study.nominal().design)
        assert env.plant is not None
        np.testing.assert_array_equal(env.plant.P[0], truth.robot.kernel_params)
        np.testing.assert_array_equal(env.plant.q, truth.actuator.drive_law().q)
        masses.add(values["body_mass"])
    assert len(masses) == 4


def test_make_and_make_vec_build_them_from_the_registry() -> None:
    env = gym.make(upright.gym.BALANCE, max_episode_steps=50)
    env.reset(seed=0)
    for _ in range(50):
        *_, terminated, truncated, _ = env.step(np.zeros(1))
        if terminated or truncated:
            break
    assert terminated or truncated
    vec = gym.make_vec(upright.gym.BALANCE, num_envs=4, vectorization_mode="vector_entry_point")
    assert isinstance(vec.unwrapped, BalanceVectorEnv) and vec.num_envs == 4
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (4, 4) and vec.observation_space.contains(obs)


def test_the_drive_goal_is_in_the_observation_and_its_error_costs_reward() -> None:
    still = DriveEnv(goal=(0.0, 0.0))
    moving = DriveEnv(goal=(0.3, 0.8))
    for env in (still, moving):
        obs, info = env.reset(seed=0)
        np.testing.assert_array_equal(obs[-2:], info["goal"])
    (_, r_still, *_), (_, r_moving, *_) = still.step(np.zeros(2)), moving.step(np.zeros(2))
    # standing still: the error is the whole goal, ((0.3/0.2)² + (0.8/0.5)² ≈ 4.8 less reward
    assert r_still - r_moving == pytest.approx((0.3 / 0.2) ** 2 + (0.8 / 0.5) ** 2, abs=0.05)
    drawn = DriveEnv()
    goals = {tuple(drawn.reset(seed=s)[1]["goal"]) for s in range(5)}
    assert len(goals) == 5 and all(abs(v) <= 0.3 and abs(w) <= 1.0 for v, w in goals)


def test_bad_input_is_refused_with_the_key_and_what_was_expected() -> None:
    env = BalanceEnv()
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(1))
    env.reset(seed=0)
    for bad in ([np.nan], [0.1, 0.2]):
        with pytest.raises(ParameterError, match="action"):
            env.step(np.array(bad))
    with pytest.raises(ParameterError, match="tilt_limit_deg"):
        BalanceEnv(tilt_limit_deg=120)
    with pytest.raises(ConfigError, match="two-wheeler"):
        BalanceEnv(tomllib.loads(config_template("turning")))
    with pytest.raises(ConfigError, match="motors"):
        BalanceEnv({})  # the seed's cart: a force, not a duty
    with pytest.raises(ConfigError, match=r"\[robust\]"):
        BalanceEnv({k: v for k, v in HOBBY.items() if k != "robust"}, randomise=True)
    with pytest.raises(ParameterError, match="num_envs"):
        BalanceVectorEnv(0)
    vec = BalanceVectorEnv(2)
    vec.reset(seed=0)
    with pytest.raises(ParameterError, match="actions"):
        vec.step(np.full((2, 1), np.inf))
    with pytest.raises(ParameterError, match="goal"):
        DriveEnv(goal=(np.nan, 0.0))
