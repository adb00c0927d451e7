"""Shared fixtures: the seed's worked example, a strategy for physically valid robots, the
turning hobby robot and a plain RK4."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import strategies as st

from upright import Robot
from upright.presets import HOBBY_TURNING

TURNING = HOBBY_TURNING
"""The hobby robot's parts with a 16 cm track, the turning robot of the driving tests."""


def rk4(robot: Any, x: Any, u: Any, h: float, n: int) -> Any:
    """n RK4 steps of h under a constant input, on numpy from ``robot.dynamics``: every state,
    shape (n + 1, ...)."""
    x = np.array(x, dtype=float)
    out = [x.copy()]
    for _ in range(n):
        k1 = robot.dynamics(x, u)
        k2 = robot.dynamics(x + h / 2 * k1, u)
        k3 = robot.dynamics(x + h / 2 * k2, u)
        k4 = robot.dynamics(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x.copy())
    return np.array(out)


def hobby_and_wrong(folder: Any) -> tuple[Any, Any]:
    """``upright init --robot hobby`` into ``folder``, and the same config with the centre of
    mass 30% high (13 cm for 10, so its default inertia m l²/3 69% high): their paths."""
    from upright.app.cli import main

    right = folder / "hobby.toml"
    assert main(["init", "--robot", "hobby", str(right)]) == 0
    text = right.read_text()
    assert "\ncom_height = 0.1 " in text
    wrong = folder / "wrong.toml"
    wrong.write_text(text.replace("\ncom_height = 0.1 ", "\ncom_height = 0.13 "))
    return right, wrong


SEED_Q = np.diag([1.0, 1.0, 10.0, 1.0])
SEED_R = np.array([[1.0]])


@pytest.fixture
def seed_robot() -> Robot:
    """M = m = 0.5 kg, l = 0.15 m, I = m l²/3, g = 9.81: the seed's Step 1."""
    return Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)


@st.composite
def robots(draw: st.DrawFn, friction: bool = True) -> Robot:
    """Physically valid robots across a range a hobbyist or a lab would build.

    The frictions are drawn relative to the robot's own scales (the base's mass and the body's
    pivot inertia over the falling time √(l/g)), up to twice critical-like damping, so that no
    draw is a model whose time constants span a million to one.
    """
    m = draw(st.floats(0.05, 20.0))
    M = draw(st.floats(0.05, 20.0))
    l = draw(st.floats(0.02, 1.5))
    I = draw(st.floats(0.01, 2.0)) * m * l**2
    g = draw(st.floats(1.0, 25.0))
    rate = (g / l) ** 0.5
    return Robot(
        base_mass=M,
        body_mass=m,
        com_height=l,
        body_inertia=I,
        gravity=g,
        base_friction=draw(st.floats(0.0, 2.0)) * (M + m) * rate if friction else 0.0,
        pivot_friction=draw(st.floats(0.0, 2.0)) * (I + m * l**2) * rate if friction else 0.0,
    )


def without(module: str, argv: list[str]) -> Any:
    """``upright ARGV`` in a fresh process where ``module`` cannot be imported (an extra
    that is not installed): the finished process, for its exit code and stderr."""
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-c", f"import sys; sys.modules[{module!r}] = None\n"
         "from upright.app.cli import main\n"
         f"sys.exit(main({argv!r}))"], capture_output=True, text=True, timeout=300)
