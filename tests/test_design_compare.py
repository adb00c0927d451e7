"""``upright design NEW --compare OLD``: both designs on the robot NEW describes. The sampled loop
(the margins' own, :func:`upright.robust.loops.sampled_loop` with the compared design) and its
gain margins (:func:`upright.robust.margins.margins`) are checked by a second route: the loop
transfer function evaluated at the phase crossings found by brentq on a fine grid of the unit
circle (python-control's frequency response the oracle of the loop gain there), and at the
Nyquist frequency; and the loop just inside a margin is stable, just outside not."""

from __future__ import annotations

import json
from pathlib import Path

import control
import numpy as np
import pytest

from upright.app.cli import main
from upright.config.build import load_config
from upright.robust.loops import sampled_loop
from upright.robust.margins import margins

from .conftest import hobby_and_wrong


@pytest.fixture(scope="module")
def configs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return hobby_and_wrong(tmp_path_factory.mktemp("compare"))


def test_the_gain_margins_are_where_the_loop_gain_crosses_minus_one(
        configs: tuple[Path, Path]) -> None:
    config = load_config(configs[0])
    loop = sampled_loop(config, design=config)  # what --compare closes: the design on a robot
    found = margins(loop, disk=False)
    down, up = found.gain_down, found.gain_up
    assert down is not None and up is not None and 0.3 < down < 1.0 < up
    dt = 1.0 / 200.0
    A, Gamma, K_c = loop.A, loop.B, -loop.C  # x⁺ = A x + Γ w, w = −k K_c x

    def _radius(k: float) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(loop.closed(k)))))

    def L(z: complex) -> complex:
        return complex((K_c @ np.linalg.solve(z * np.eye(A.shape[0]) - A, Gamma))[0, 0])

    # the phase crossings found here, not python-control's: its crossover finder returned a
    # frequency where L = 9.38 + 7.47j on another CPU (an approximate root of a polynomial);
    # here every sign change of Im L on a fine grid of the unit circle, refined by brentq to
    # the arithmetic's precision, and python-control's frequency response as the oracle of L
    from scipy.optimize import brentq

    w = np.linspace(1e-3, np.pi / dt, 20001)[:-1]
    im = np.array([L(np.exp(1j * wk * dt)).imag for wk in w])
    crossings = [brentq(lambda v: L(np.exp(1j * v * dt)).imag, w[i], w[i + 1], xtol=1e-12)
                 for i in np.flatnonzero(np.sign(im[:-1]) != np.sign(im[1:]))]
    negative = [wc for wc in crossings if L(np.exp(1j * wc * dt)).real < 0]
    assert negative, crossings
    loops = [L(np.exp(1j * wc * dt)) for wc in negative]
    response = control.frequency_response(
        control.ss(A, Gamma, K_c, np.zeros((1, 1)), dt), negative)
    np.testing.assert_allclose(np.ravel(response.complex), loops, rtol=1e-9)
    # the lower margin: the crossing with the smallest |L| above 1 (the first gain reduction
    # at which the Nyquist plot passes through −1)
    above = [abs(v) for v in loops if abs(v) > 1.0]
    assert above and down == pytest.approx(1.0 / min(above), rel=1e-5)
    at_nyquist = L(-1.0)
    assert up == pytest.approx(1.0 / abs(at_nyquist), rel=1e-5) and at_nyquist.real < 0
    for margin in (down, up):
        assert _radius(margin * (1 + 1e-4) if margin > 1 else margin * (1 - 1e-4)) > 1.0
        assert _radius(margin * (1 - 1e-4) if margin > 1 else margin * (1 + 1e-4)) < 1.0


def test_the_old_design_on_the_identified_robot(configs: tuple[Path, Path],
                                                capsys: pytest.CaptureFixture[str]) -> None:
    right, wrong = configs
    capsys.readouterr()
    assert main(["design", str(right), "--compare", str(wrong), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["parameters"]["com_height"] == [0.13, 0.1]
    old, new = result["old"], result["new"]
    assert old["gains"] != new["gains"] and old["stable"] and new["stable"]
    # the design made for the wrong robot (its estimator's model too) leans further through
    # the push (measured: 18.5° against 12.5°; designed on torque it was 19.5° against 5.7°)
    assert old["run"]["peak_tilt_deg"] > 1.3 * new["run"]["peak_tilt_deg"]
    assert main(["design", str(right), "--compare", str(wrong)]) == 0
    assert "stayed up" in capsys.readouterr().out


def test_comparing_different_robots_is_one_line(configs: tuple[Path, Path],
                                                capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    assert main(["design", str(configs[0]), "--compare", "nonexistent.toml"]) == 2
    assert main(["design", "--compare", str(configs[0])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "no such file" in err[0] and "same two-wheeled" in err[1]


def test_compares_margins_are_designs_sampled_state_feedback_row(
        configs: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 25: `design` and `design --compare` gave two different "gain margins" for one
    design, with nothing saying where each loop was broken. Both break it at the duty, and a
    design compared with itself has the margins of design's "LQR at N Hz" row (two routes:
    bisection on the closed loop's radius, and the eigenvalue crossings); the table names the
    break point."""
    from upright.app.compare import compare_designs
    from upright.robust.loops import loop_margins

    config = load_config(configs[0])
    compared = compare_designs(config, config)["new"]
    (sampled,) = [row for row in loop_margins(config) if row["loop"] == "sampled"]
    assert compared["gain_margin_down"] == pytest.approx(sampled["gain_down"], rel=1e-5)
    assert compared["gain_margin_up"] == pytest.approx(sampled["gain_up"], rel=1e-5)
    assert main(["design", str(configs[0]), "--compare", str(configs[1])]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "the loop broken at the duty" in out and 'design\'s "LQR at N Hz" row' in out
