"""The seed's "large Q/R is fast and aggressive, small Q/R gentle and slow", measured.

    python examples/lqr_tradeoff.py [OUTDIR]
"""

import itertools
import math
import sys
from pathlib import Path

from upright import Robot, StateFeedback, lqr, simulate
from upright.app.viz import plot
from upright.sim.metrics import metrics

robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
model = robot.linearize()
runs, rows = [], []
for scale in (0.1, 1.0, 10.0, 100.0):
    design = lqr(model, [scale * q for q in (1.0, 1.0, 10.0, 1.0)], 1.0)
    run = simulate(robot, StateFeedback.from_design(design), x0=[0, 0, 0.1, 0], duration=10.0,
                   label=f"Q/R × {scale:g}")
    m = metrics(run)
    slowest = min(-pole.real for pole in design.poles)  # the decay rate of the slowest mode
    rows.append((scale, m.position_settling_time, m.peak_force, m.effort, slowest))
    runs.append(run)
print(" Q/R scale | base settles (s) | peak |F| (N) | ∫F² dt (N²s) | slowest pole (1/s)")
for scale, settle, peak, effort, slow in rows:
    print(f"{scale:10g} | {settle:16.3f} | {peak:12.3f} | {effort:12.4f} | {slow:.3f}")
settles = [row[1] for row in rows]
peaks = [row[2] for row in rows]
assert all(a > b for a, b in itertools.pairwise(settles)), "larger Q/R is faster"
assert all(a < b for a, b in itertools.pairwise(peaks)), "and pushes harder"
print(f"from ×0.1 to ×100: {settles[0] / settles[-1]:.1f}× faster, "
      f"{peaks[-1] / peaks[0]:.1f}× the peak force ({math.degrees(0.1):.1f}° start)")

if len(sys.argv) > 1:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    print("wrote", plot(runs, out / "lqr_tradeoff.png"))
