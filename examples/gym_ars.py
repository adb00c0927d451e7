"""Train a linear policy to balance the hobby robot with augmented random search (Mania,
Guy & Recht 2018, ARS V1-t), numpy only, on upright's vector environment — every robot drawn
from the config's [robust] table, every episode pushed — and compare it with the LQR on the
same robots.

The policy sees what a hobbyist's loop computes from the sensors: a complementary filter's
tilt (gyro integrated, pulled towards the accelerometer's atan2 with a 0.5 s time constant),
the gyro's rate, the wheel's angle and its rate from the encoder's last two readings. The LQR
is designed on the duty (:func:`upright.actuate.pwm.duty_model`) and acts on the true state:
the best a state-feedback design can do, not something the robot can run.

    python examples/gym_ars.py            # about a minute on two cores
"""

from __future__ import annotations

import tomllib

import numpy as np

import upright.gym  # noqa: F401  (registers the environments)
from upright import lqr
from upright.actuate.pwm import duty_model
from upright.app.template import config_template
from upright.gym.vector import BalanceVectorEnv

CONFIG = tomllib.loads(config_template("hobby"))
CONFIG["scenario"]["duration"] = 4.0  # 800 steps at 200 Hz
CONFIG["disturbance"] = [{"kind": "push", "time": 2.0, "impulse": 0.3}]


class Features:
    """The policy's inputs from the observations of N robots: [tilt, tilt rate, wheel angle,
    wheel rate] (rad, rad/s), a complementary filter and a finite difference."""

    def __init__(self, N: int, dt: float, tau: float = 0.5) -> None:
        self.dt, self.alpha = dt, tau / (tau + dt)
        self.tilt = np.zeros(N)
        self.wheel = np.zeros(N)

    def start(self, obs: np.ndarray, which: np.ndarray) -> None:
        self.tilt[which] = np.arctan2(obs[which, 0], obs[which, 1])
        self.wheel[which] = obs[which, 3] - self.tilt[which]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        a_fwd, a_up, gyro, encoder = obs.T
        self.tilt = self.alpha * (self.tilt + gyro * self.dt) + (1 - self.alpha) * np.arctan2(
            a_fwd, a_up)
        wheel = encoder - self.tilt  # the encoder reads the wheel relative to the body
        rate = (wheel - self.wheel) / self.dt
        self.wheel = wheel
        return np.stack([self.tilt, gyro, wheel, rate], axis=1)


def episodes(env: BalanceVectorEnv, policy, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One episode of each env under ``policy(features, info) -> duties``: its return and
    whether it stood to the end."""
    N = env.num_envs
    obs, info = env.reset(seed=seed)
    features = Features(N, env.dt)
    features.start(obs, np.ones(N, dtype=bool))
    returns, running, stood = np.zeros(N), np.ones(N, dtype=bool), np.zeros(N, dtype=bool)
    while running.any():
        f = features(obs)
        obs, reward, terminated, truncated, info = env.step(policy(f, info))
        returns += np.where(running, reward, 0.0)
        stood |= running & truncated
        running &= ~(terminated | truncated)
    return returns, stood


def train(iterations: int = 100, directions: int = 16, best: int = 8, step: float = 0.02,
          noise: float = 0.1, seed: int = 0, verbose: bool = True) -> np.ndarray:
    """ARS V1-t: M (1 × 4); each iteration 2·directions rollouts on drawn robots, all at once.
    Observations normalised by fixed scales (the features' typical sizes)."""
    scale = np.array([0.1, 1.0, 5.0, 20.0])  # rad, rad/s, rad, rad/s
    rng = np.random.default_rng(seed)
    env = BalanceVectorEnv(2 * directions, CONFIG, randomise=True)
    M = np.zeros(4)
    for it in range(iterations):
        delta = rng.standard_normal((directions, 4))
        rows = np.concatenate([M + noise * delta, M - noise * delta])  # one policy an env
        ret, _ = episodes(env, lambda f, _info, rows=rows: np.sum(rows * f / scale, axis=1,
                                                                  keepdims=True),
                          seed=int(rng.integers(2**31)))
        plus, minus = ret[:directions], ret[directions:]
        top = np.argsort(np.maximum(plus, minus))[-best:]
        sigma = np.std(np.concatenate([plus[top], minus[top]])) or 1.0
        M = M + step / (best * sigma) * ((plus[top] - minus[top]) @ delta[top])
        if verbose and it % 10 == 9:
            print(f"iteration {it + 1}: mean return {ret.mean():.0f} of {env.steps}")
    env.close()
    return M / scale  # the gain on the features themselves


def compare(gain: np.ndarray, robots: int = 100, seed: int = 12345) -> dict[str, tuple]:
    """The trained policy and the duty LQR on the same drawn robots (the same seeds)."""
    env = BalanceVectorEnv(robots, CONFIG, randomise=True)
    d = env.source.design
    K = np.asarray(lqr(duty_model(d.robot, d.drive.motor, d.drive.battery.open_circuit,
                                  d.drive.motors), [1000, 1, 10, 1], 1.0).K)
    out = {}
    for name, policy in (("ARS linear policy (sensors)", lambda f, _i: f @ gain[:, None]),
                         ("duty LQR (true state)", lambda _f, i: -(i["state"] @ K.T))):
        ret, stood = episodes(env, policy, seed)
        out[name] = (float(ret.mean() / env.steps), float(stood.mean()))
    env.close()
    return out


def main() -> None:
    gain = train()
    print("policy gain on [tilt, tilt rate, wheel angle, wheel rate]:",
          np.array2string(gain, precision=3))
    results = compare(gain)
    for name, (reward, stood) in results.items():
        print(f"{name}: stood through the push on {stood:.0%} of 100 drawn robots, "
              f"mean reward per step {reward:.3f}")
    (ars_reward, ars_stood), (lqr_reward, lqr_stood) = results.values()
    # the lesson: a linear policy learnt from the sensors alone balances robots it never saw
    # (the evaluation's draws are not the training's) about as well as the LQR on the truth
    assert ars_stood >= 0.9 and lqr_stood >= 0.95, results
    assert ars_reward > 0.9 * lqr_reward, results


if __name__ == "__main__":
    main()
