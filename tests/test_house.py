"""The house's contracts that a reviewer would otherwise check by reading (issue 28): the
engine and the export take blocks apart only through the blocks' declared interfaces."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import upright

ROOT = Path(upright.__file__).parent


@pytest.mark.parametrize("module", ["sim/_compiled.py", "sim/_feedback.py", "sim/_stack.py",
                                    "sim/records.py",
                                    "export/record.py"])
def test_the_engine_and_the_export_read_no_private_attribute_of_another_object(
        module: str) -> None:
    tree = ast.parse((ROOT / module).read_text(encoding="utf-8"))
    reached = [f"{module}:{node.lineno}: {ast.unparse(node)}" for node in ast.walk(tree)
               if isinstance(node, ast.Attribute) and node.attr.startswith("_")
               and not node.attr.startswith("__")
               and not (isinstance(node.value, ast.Name) and node.value.id == "self")]
    assert reached == []


def test_the_laws_the_compiled_engine_runs_hand_over_their_kernel_arrays() -> None:
    """StateFeedback, PID and CascadePID are Kernels; what they hand over is what the
    compiled loop reads (the engines' bit-equality tests hold the arithmetic)."""
    import numpy as np

    from upright import Robot, lqr
    from upright.control.controllers import PID, CascadePID, StateFeedback
    from upright.errors import ParameterError
    from upright.interfaces import Kernel
    from upright.sim._compiled import controller_arrays

    robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
    design = lqr(robot.linearize(), np.diag([1.0, 1.0, 10.0, 1.0]), 1.0)
    law = StateFeedback.from_design(design)
    cascade = CascadePID.from_state_feedback(design.K)
    for block in (law, PID(20.0, 1.0, 2.0), cascade):
        assert isinstance(block, Kernel)
    kind, cp, cs = controller_arrays(law, 3)
    assert kind == law.kind and cs.shape == (3, 1)
    np.testing.assert_array_equal(cp, [law.offset[0], *design.K[0], law.u_eq[0]])
    kind, cp, cs = controller_arrays(cascade, 2)
    assert cp.size == 2 * len(cascade.inner.params()) + 2 and cp[-1] == cascade.outer_every
    assert cs.shape == (2, 2 * len(cascade.inner.initial_state()) + 2)
    with pytest.raises(ParameterError, match="K"):
        StateFeedback(np.ones((2, 4))).params()


def test_the_adding_a_block_walkthrough_adds_a_filter_that_runs() -> None:
    """docs/adding-a-block.md, run as written: its Mahony filter and its one registry row
    make a kind the config accepts, the simulator runs (on the Python engine, said), the
    margins leave out (it has no linearisation) and the export refuses by name; nothing
    else was edited."""
    import re

    import numpy as np

    from upright.app.demo import SEED_DEMO
    from upright.config import parse_config
    from upright.config.estimators import KINDS
    from upright.errors import ConfigError
    from upright.export.record import design_record
    from upright.robust.loops import loop_margins

    page = (ROOT.parent.parent / "docs" / "adding-a-block.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", page, flags=re.S)[:2]  # the filter's two
    assert "class MahonyTilt" in blocks[0] and 'KINDS["mahony"]' in blocks[1]
    document = {**SEED_DEMO, "estimator": {"kind": "mahony"}}
    registered = dict(KINDS)
    KINDS.pop("mahony", None)
    with pytest.raises(ConfigError, match="estimator.kind = 'mahony': expected 'ekf'"):
        parse_config(document)
    namespace: dict[str, object] = {}
    try:
        for block in blocks:
            exec(compile(block, "docs/adding-a-block.md", "exec"), namespace)
        config = parse_config(document)
        run = config.run("lqr")
        assert run.meta["engine"] == "python" and "MahonyTilt" in run.meta["engine_reason"]
        # against the complementary filter on the same robot, push and noise: as well held
        # (the seed's 0.5 N·s push at 5 s, which the raw tilt and the tilt Kalman fall to)
        ours = parse_config({**document, "estimator": {"kind": "complementary"}}).run("lqr")

        def peak_and_error(r: object) -> tuple[float, float]:
            S = (r.x.shape[0] - 1) // r.x_hat.shape[0]  # type: ignore[attr-defined]
            tilt = r.x[:-1:S, 2][:len(r.x_hat)]  # type: ignore[attr-defined]
            error = np.degrees(r.x_hat[:, 2] - tilt)  # type: ignore[attr-defined]
            return (float(np.degrees(np.abs(r.x[:, 2]).max())),  # type: ignore[attr-defined]
                    float(np.sqrt(np.mean(error**2))))

        assert run.status == "completed" and ours.status == "completed"
        (peak, error), (their_peak, their_error) = peak_and_error(run), peak_and_error(ours)
        assert peak < 1.1 * their_peak and error < 1.1 * their_error
        assert [row["loop"] for row in loop_margins(config)] == ["lqr", "sampled"]
        with pytest.raises(ConfigError, match="'mahony'"):
            design_record(config)
    finally:
        KINDS.pop("mahony", None)
    with pytest.raises(ConfigError, match="'mahony'"):
        parse_config(document)  # gone with its row
    KINDS.update(registered)


def test_the_adding_a_block_walkthrough_adds_a_control_law_the_cli_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """docs/adding-a-block.md's control law and its one registry row: the config runs it
    through the seed's push (on the Python engine, said) as the LQR whose gains it rounds
    does, ``upright simulate --controller pd_pd`` offers and runs it, the export refuses it
    naming what it has; without the row every one of them refuses it."""
    import json
    import re

    import numpy as np

    from upright.app.cli import main
    from upright.app.demo import SEED_DEMO
    from upright.config import parse_config
    from upright.config.controllers import KINDS
    from upright.errors import ConfigError
    from upright.export.record import design_record

    page = (ROOT.parent.parent / "docs" / "adding-a-block.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", page, flags=re.S)[2:4]
    assert "class TwoPD" in blocks[0] and 'KINDS["pd_pd"]' in blocks[1]
    config = parse_config(SEED_DEMO)
    with pytest.raises(ConfigError, match="controller = 'pd_pd': expected one of lqr, pid, "
                                          "cascade, place"):
        config.run("pd_pd")
    namespace: dict[str, object] = {}
    try:
        for block in blocks:
            exec(compile(block, "docs/adding-a-block.md", "exec"), namespace)
        run, lqr = config.run("pd_pd"), config.run("lqr")
        assert run.status == lqr.status == "completed"
        assert run.meta["engine"] == "python" and "TwoPD" in run.meta["engine_reason"]
        # the LQR's gains rounded: the same push held, the tilt's peak within 10%
        peak, lqr_peak = (float(np.abs(r.x[:, 2]).max()) for r in (run, lqr))
        assert abs(peak / lqr_peak - 1.0) < 0.1
        assert main(["simulate", "--controller", "pd_pd", "--out", str(tmp_path / "pd"),
                     "--json"]) == 0
        shown = json.loads(capsys.readouterr().out)
        assert shown["status"] == "completed"
        with pytest.raises(ConfigError, match="controller = 'pd_pd': the export has lqr, "
                                              "pid and place"):
            design_record(config, "pd_pd")
    finally:
        KINDS.pop("pd_pd", None)
    with pytest.raises(SystemExit) as refused:
        main(["simulate", "--controller", "pd_pd", "--out", str(tmp_path / "gone")])
    assert refused.value.code == 2 and "invalid choice: 'pd_pd'" in capsys.readouterr().err


def test_a_drive_law_row_makes_the_integrators_tables() -> None:
    """docs/adding-a-block.md's stepper, step 1: a row in upright._codes.DRIVE_LAWS, before the
    integrator is imported, gives its compiled copies for every plant kind (named by the row's
    word), its name and what its command is; nothing else was edited."""
    import json
    import subprocess
    import sys

    code = ("import json, upright._codes as codes\n"
            "codes.DRIVE_LAWS[7] = ('stepper', 'speed', 'a wheel speed held by steppers')\n"
            "from upright.plants import integrate\n"
            "from upright.interfaces import DriveLaw\n"
            "print(json.dumps({'physics': sorted(integrate.PHYSICS[k].py_func.__name__\n"
            "                      for k in integrate.PHYSICS if k[1] == 7),\n"
            "                  'name': integrate.DRIVE_NAMES[7], 'input': DriveLaw(kind=7).input,\n"
            "                  'motor': DriveLaw(kind=codes.MOTOR).input}))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert json.loads(done.stdout) == {"physics": ["_cartpole_stepper", "_wheeled_stepper"],
                                       "name": "stepper", "input": "speed", "motor": "duty"}
