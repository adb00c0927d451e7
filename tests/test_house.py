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
