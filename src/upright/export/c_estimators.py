"""The exported estimators in C: the Kalman filter (Joseph form), the steady-state Kalman
filter and the TiltKalman, each the same operations in the same order as its Python object."""

from __future__ import annotations

from typing import Any

from upright.export.c_text import c_array, c_number, fragment

__all__ = ["estimator_c"]


def _linear_model(est: dict[str, Any], ny: int, extra: list[tuple[str, str, str]],
                  reset: str = "") -> str:
    """The linearised model's arrays, the filter's own, and the reset to x0."""
    arrays = [c_array("AD", est["Ad"], "Ad, 6 x 6"), c_array("BD", est["Bd"], "Bd, 6"),
              c_array("CM", est["C"], f"C, {ny} x 6"), c_array("DM", est["D"], f"D, {ny}"),
              c_array("Y0", est["y0"], f"y0, {ny}")]
    arrays += [c_array(name, est[key], comment) for name, key, comment in extra]
    return "\n".join(arrays) + f"""#define EST_NY {ny}  /* the filter's measurements */

static void estimator_reset(up_state *s, const up_real x0[4]) {{
    int i;
    for (i = 0; i < 4; ++i) s->z[i] = x0[i];
    s->z[4] = C(0.0);
    s->z[5] = C(0.0);
{reset}}}
"""


def _gate_constants(est: dict[str, Any]) -> str:
    """The Kalman filter's outlier gate's constants (:func:`upright.estimate._kf.gate`)."""
    threshold = est.get("gate_threshold")
    limit = "UP_INF" if threshold is None else c_number(threshold)
    return (f"static const up_real GATE_T = {limit};\n"
            f"#define MAX_REJECTIONS {int(est.get('max_rejections', 1))}\n")


def _steady_kalman(est: dict[str, Any], ny: int) -> str:
    return "\n".join([
        "/* Kalman filter at steady state (fixed gain K, from the discrete Riccati\n"
        "   equation) on the linearised robot:\n"
        "   z' = Ad z + Bd u, z += K (y - C z - D u - y0). */",
        _linear_model(est, ny, extra=[("KG", "K", f"K, 6 x {ny}")]), fragment("steady_kalman.c")])


def _kalman(est: dict[str, Any], ny: int) -> str:
    return "\n".join([
        "/* Kalman filter on the linearised robot, discretised at dt (ZOH):\n"
        "   z' = Ad z + Bd u,  y = C z + D u + y0. Joseph-form batch update. */",
        _linear_model(est, ny, extra=[("QN", "Q", "Q, 6 x 6"), ("RN", "R", f"R, {ny} x {ny}"),
                                      ("P0", "P0", "P0, 6 x 6")],
                      reset="    for (i = 0; i < 36; ++i) s->P[i] = P0[i];\n"
                            "    for (i = 0; i < UP_NY; ++i) s->rejections[i] = 0;\n"),
        _gate_constants(est), fragment("kalman.c")])


def _tilt_kalman(est: dict[str, Any], record: dict[str, Any]) -> str:
    enc = record["encoder"]
    if enc is None:
        position = "    (void)s; (void)y;  /* no encoder: the position is not known */"
    else:
        measure = ("y[3]" if enc["mount"] == "rail"
                   else f"C({c_number(enc['wheel_radius'])}) * (y[3] - s->angle)")
        position = (f"    up_real x, alpha;\n"
                    f"    if (!isfinite(y[3])) return;  /* no reading: position held */\n"
                    f"    x = {measure};\n"
                    f"    alpha = VF / (VF + C(UP_DT));\n"
                    f"    s->pv = alpha * s->pv + (C(1.0) - alpha) * (x - s->px) / C(UP_DT);\n"
                    f"    s->px = x;")
    return f"""/* TiltKalman (TKJ Electronics' filter, radians): angle and gyro bias; x, x_dot
   from the encoder through a first-order velocity filter. */
static const up_real QA = {c_number(est['q_angle'])};  /* rad^2/s */
static const up_real QB = {c_number(est['q_bias'])};  /* rad^2/s^3 */
static const up_real RM = {c_number(est['r_measure'])};  /* rad^2 */
static const up_real VF = {c_number(est['velocity_filter'])};  /* s */

static void estimator_reset(up_state *s, const up_real x0[4]) {{
    s->angle = x0[2]; s->bias = C(0.0); s->rate = x0[3];
    s->P2[0] = s->P2[1] = s->P2[2] = s->P2[3] = C(0.0);
    s->px = x0[0]; s->pv = x0[1];
}}

static void position(up_state *s, const up_real y[UP_NY]) {{
{position}
}}

""" + fragment("tilt_kalman.c")


def estimator_c(est: dict[str, Any], record: dict[str, Any], ny: int) -> str:
    """The C of the record's estimator: its constants and reset, then its step (checked-in C,
    ``csrc/loop``)."""
    if est["kind"] == "steady_kalman":
        return _steady_kalman(est, ny)
    if est["kind"] == "kalman":
        return _kalman(est, ny)
    return _tilt_kalman(est, record)
