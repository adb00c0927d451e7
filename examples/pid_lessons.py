"""The seed's PID lessons on its robot: P alone swings, PD balances, PID removes a steady offset.

    python examples/pid_lessons.py [OUTDIR]
"""

import math
import sys
from pathlib import Path

import numpy as np

from upright import PID, ConstantTorque, Robot, simulate
from upright.app.viz import plot

robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
start = [0.0, 0.0, 0.1, 0.0]  # 0.1 rad (5.7°) of tilt

p_only = simulate(robot, PID(30.0), x0=start, duration=5.0, label="P")
pd = simulate(robot, PID(30.0, 0.0, 2.5), x0=start, duration=5.0, label="PD")
late_swing = np.abs(p_only.x[p_only.t > 3.0, 2]).max() if not p_only.fell else math.inf
print(f"P alone (kp = 30): {'fell' if p_only.fell else 'no damping'}; "
      f"|θ| after 3 s reaches {math.degrees(late_swing):.1f}°")
print(f"PD (kp = 30, kd = 2.5): |θ| after 3 s ≤ "
      f"{math.degrees(np.abs(pd.x[pd.t > 3.0, 2]).max()):.4f}°")
assert p_only.fell or late_swing > 0.05
assert not pd.fell and np.abs(pd.x[pd.t > 3.0, 2]).max() < 1e-3

# a constant torque on the body (its centre of mass 5 mm off the axle's vertical)
offset = [ConstantTorque(0.5 * 9.81 * 0.005)]
pd_off = simulate(robot, PID(30.0, 0.0, 2.5), x0=[0, 0, 0, 0], duration=5.0,
                  disturbances=offset, label="PD + offset")
pid_off = simulate(robot, PID(30.0, 60.0, 2.5), x0=[0, 0, 0, 0], duration=5.0,
                   disturbances=offset, label="PID + offset")
print(f"with a constant torque: PD holds a tilt of {math.degrees(pd_off.x[-1, 2]):.3f}°, "
      f"PID brings it to {math.degrees(pid_off.x[-1, 2]):.2e}° "
      f"(and the base rolls on at {pid_off.x[-1, 1]:.2f} m/s: a tilt loop holds no position)")
assert abs(pd_off.x[-1, 2]) > 1e-3 and abs(pid_off.x[-1, 2]) < 1e-5

if len(sys.argv) > 1:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    print("wrote", plot([p_only, pd, pd_off, pid_off], out / "pid_lessons.png"))
