"""The integer codes shared by the compiled kernels and the Python that calls them (plain
constants: importing them costs nothing, and numba reads them as compile-time constants)."""

OK, FELL, NONFINITE = 0, 1, 2
"""Status of one robot in a run: running or completed, on the floor, non-finite state."""
CARTPOLE, WHEELED, DIFFDRIVE = 0, 1, 2
"""Plant kinds (``Robot.kernel_kind``, ``WheeledRobot.kernel_kind``,
``DiffDriveRobot.kernel_kind``)."""
PASS, MOTOR = 0, 1
"""Drive-law kinds: the held command is the plant's input; DC motors on a battery."""
DRIVE_LAWS = {
    PASS: ("pass", "force", "the held command is the plant's input (a force or a torque)"),
    MOTOR: ("motor", "duty", "DC motors on a battery: the command a PWM duty whose torque "
                             "falls with the wheels' speed"),
}
"""The drive laws, by kind: the word in the names of their compiled copies, what the command
is, and what the law does. The integrator's tables (:data:`upright.plants.integrate.PHYSICS`,
``DRIVE_NAMES``) and :attr:`upright.interfaces.DriveLaw.input` are made from it; a new law is
a row here and its branches in ``upright.plants.integrate`` (docs/adding-a-block.md)."""
ENC_NONE, ENC_MOTOR, ENC_RAIL = 0, 1, 2
"""Encoder kinds: none, on a motor shaft (x/r + θ), on a rail (x)."""
ROBOT_MODEL, LINEAR_MODEL = 0, 1
"""Kinds of the EKF's model: the nonlinear robot with its sensors; z' = Ad z + Bd u."""
STATE_FEEDBACK, PID_LAW, CASCADE_LAW = 0, 1, 2
"""Controller kinds of the compiled engine: u = offset − Kx, a PID, a cascade of two PIDs."""
