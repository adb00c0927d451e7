"""Integral windup: a long push saturates the motors; clamping recovers, plain integration does not.

    python examples/windup.py [OUTDIR]
"""

import math
import sys
from pathlib import Path

from upright import PID, ConstantForce, Robot, Saturation, simulate
from upright.app.viz import plot
from upright.sim.metrics import metrics

robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
push = [ConstantForce(start=0.5, end=0.7, force=4.0)]  # 4 N on the body for 0.2 s
runs = {}
for anti_windup in ("clamping", "back-calculation", "none"):
    pid = PID(30.0, 200.0, 2.5, derivative="measured", anti_windup=anti_windup)
    runs[anti_windup] = simulate(robot, pid, x0=[0, 0, 0, 0], duration=6.0, disturbances=push,
                                 actuator=Saturation(5.0), label=f"PID, {anti_windup}")
for name, run in runs.items():
    m = metrics(run)
    state = f"fell at {m.fell_at:.3f} s" if m.fell else (
        f"recovered, overshoot {math.degrees(m.overshoot):.1f}°, settled in {m.settling_time} s")
    print(f"{name:>16}: saturated {100 * m.saturated_fraction:4.1f}% of the time; {state}")
clamped, plain = metrics(runs["clamping"]), metrics(runs["none"])
assert not clamped.fell
assert plain.fell or plain.overshoot >= 2 * clamped.overshoot

if len(sys.argv) > 1:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    print("wrote", plot(list(runs.values()), out / "windup.png"))
