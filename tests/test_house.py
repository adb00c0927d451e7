"""The house's contracts that a reviewer would otherwise check by reading (issue 28): the
engine and the export take blocks apart only through the blocks' declared interfaces."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import upright

ROOT = Path(upright.__file__).parent


@pytest.mark.parametrize("module", ["sim/_compiled.py", "export/record.py"])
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
    blocks = re.findall(r"```python\n(.*?)```", page, flags=re.S)
    assert len(blocks) == 2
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
