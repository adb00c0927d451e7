"""The exported estimators in C: the Kalman filter (Joseph form), the steady-state Kalman
filter and the TiltKalman, each the same operations in the same order as its Python object."""

from __future__ import annotations

from typing import Any

from upright.export.c_text import c_array, c_number

__all__ = ["estimator_c"]


def _linear_model(est: dict[str, Any], ny: int, extra: list[tuple[str, str, str]],
                  reset: str = "") -> str:
    """The linearised model's arrays, the filter's own, and the reset to x0."""
    arrays = [c_array("AD", est["Ad"], "Ad, 6 x 6"), c_array("BD", est["Bd"], "Bd, 6"),
              c_array("CM", est["C"], f"C, {ny} x 6"), c_array("DM", est["D"], f"D, {ny}"),
              c_array("Y0", est["y0"], f"y0, {ny}")]
    arrays += [c_array(name, est[key], comment) for name, key, comment in extra]
    return "\n".join(arrays) + f"""
static void estimator_reset(up_state *s, const up_real x0[4]) {{
    int i;
    for (i = 0; i < 4; ++i) s->z[i] = x0[i];
    s->z[4] = C(0.0);
    s->z[5] = C(0.0);
{reset}}}
"""


def _gate_c(est: dict[str, Any], ny: int) -> str:
    """The Kalman filter's outlier gate (:func:`upright.estimate._kf.gate`), line for line."""
    threshold = est.get("gate_threshold")
    limit = "UP_INF" if threshold is None else c_number(threshold)
    return f"""
/* The outlier gate: channel i fails when its innovation is not finite or nu_i^2 > T S_ii. One
   failing channel is a wild sample and is left out of this update; two at once, or one
   failing again after MAX_REJECTIONS, is the model (a push): every finite channel is used. */
static const up_real GATE_T = {limit};
#define MAX_REJECTIONS {int(est.get("max_rejections", 1))}

static void gate(up_state *s, up_real nu[{ny}], up_real S[{ny * ny}], up_real PCt[{6 * ny}]) {{
    int i, j, failing = 0, again = 0, model_wrong;
    for (i = 0; i < {ny}; ++i)
        if (!(isfinite(nu[i]) && nu[i] * nu[i] <= GATE_T * S[i * {ny} + i])) {{
            ++failing;
            again = again || s->rejections[i] >= MAX_REJECTIONS;
        }}
    model_wrong = failing >= 2 || again;
    for (i = 0; i < {ny}; ++i) {{
        int wild = !(nu[i] * nu[i] <= GATE_T * S[i * {ny} + i]);
        if (!isfinite(nu[i]) || (wild && !model_wrong)) {{
            for (j = 0; j < {ny}; ++j) {{
                S[i * {ny} + j] = C(0.0);
                S[j * {ny} + i] = C(0.0);
            }}
            S[i * {ny} + i] = C(1.0);
            for (j = 0; j < 6; ++j) PCt[j * {ny} + i] = C(0.0);
            nu[i] = C(0.0);
            ++s->rejections[i];
        }} else {{
            s->rejections[i] = 0;
        }}
    }}
}}
"""


def estimator_c(est: dict[str, Any], record: dict[str, Any], ny: int) -> str:
    """The C of the record's estimator: reset and step."""
    if est["kind"] == "steady_kalman":
        return "\n".join([
            "/* Kalman filter at steady state (fixed gain K, from the discrete Riccati\n"
            "   equation) on the linearised robot:\n"
            "   z' = Ad z + Bd u, z += K (y - C z - D u - y0). */",
            _linear_model(est, ny, extra=[("KG", "K", f"K, 6 x {ny}")]),
            f"""
void up_estimator_step(up_state *s, const up_real y[UP_NY], up_real u, up_real x_hat[4]) {{
    up_real z[6], nu[{ny}], v;
    int i, j;
    for (i = 0; i < 6; ++i) {{
        v = C(0.0);
        for (j = 0; j < 6; ++j) v += AD[i * 6 + j] * s->z[j];
        z[i] = v + BD[i] * u;
    }}
    for (i = 0; i < {ny}; ++i) {{
        v = C(0.0);
        for (j = 0; j < 6; ++j) v += CM[i * 6 + j] * z[j];
        nu[i] = y[i] - (v + DM[i] * u + Y0[i]);
    }}
    for (i = 0; i < 6; ++i) {{
        v = C(0.0);
        for (j = 0; j < {ny}; ++j) v += KG[i * {ny} + j] * nu[j];
        s->z[i] = z[i] + v;
    }}
    for (i = 0; i < 4; ++i) x_hat[i] = s->z[i];
}}
"""])
    if est["kind"] == "kalman":
        return "\n".join([
            "/* Kalman filter on the linearised robot, discretised at dt (ZOH):\n"
            "   z' = Ad z + Bd u,  y = C z + D u + y0. Joseph-form batch update. */",
            _linear_model(est, ny, extra=[("QN", "Q", "Q, 6 x 6"), ("RN", "R", f"R, {ny} x {ny}"),
                                          ("P0", "P0", "P0, 6 x 6")],
                          reset="    for (i = 0; i < 36; ++i) s->P[i] = P0[i];\n"
                                "    for (i = 0; i < UP_NY; ++i) s->rejections[i] = 0;\n"),
            _gate_c(est, ny),
            f"""
/* x = A^-1 b for the small symmetric S (Gaussian elimination, partial pivoting). */
static void solve(up_real A[{ny * ny}], up_real b[{ny * 6}]) {{
    int i, j, k, c, pivot;
    for (k = 0; k < {ny}; ++k) {{
        pivot = k;
        for (i = k + 1; i < {ny}; ++i)
            if (UP_FABS(A[i * {ny} + k]) > UP_FABS(A[pivot * {ny} + k])) pivot = i;
        if (pivot != k) {{
            for (j = 0; j < {ny}; ++j) {{
                up_real t = A[k * {ny} + j]; A[k * {ny} + j] = A[pivot * {ny} + j];
                A[pivot * {ny} + j] = t;
            }}
            for (c = 0; c < 6; ++c) {{
                up_real t = b[k * 6 + c]; b[k * 6 + c] = b[pivot * 6 + c]; b[pivot * 6 + c] = t;
            }}
        }}
        for (i = k + 1; i < {ny}; ++i) {{
            up_real f = A[i * {ny} + k] / A[k * {ny} + k];
            for (j = k; j < {ny}; ++j) A[i * {ny} + j] -= f * A[k * {ny} + j];
            for (c = 0; c < 6; ++c) b[i * 6 + c] -= f * b[k * 6 + c];
        }}
    }}
    for (k = {ny} - 1; k >= 0; --k) {{
        for (c = 0; c < 6; ++c) {{
            up_real v = b[k * 6 + c];
            for (j = k + 1; j < {ny}; ++j) v -= A[k * {ny} + j] * b[j * 6 + c];
            b[k * 6 + c] = v / A[k * {ny} + k];
        }}
    }}
}}

void up_estimator_step(up_state *s, const up_real y[UP_NY], up_real u, up_real x_hat[4]) {{
    up_real z[6], T[36], P[36], S[{ny * ny}], PCt[{6 * ny}], Kt[{ny * 6}], K[{6 * ny}];
    up_real IKH[36], nu[{ny}], v;
    int i, j, k;
    for (i = 0; i < 6; ++i) {{                          /* predict */
        v = C(0.0);
        for (j = 0; j < 6; ++j) v += AD[i * 6 + j] * s->z[j];
        z[i] = v + BD[i] * u;
    }}
    for (i = 0; i < 6; ++i)
        for (j = 0; j < 6; ++j) {{
            v = C(0.0);
            for (k = 0; k < 6; ++k) v += AD[i * 6 + k] * s->P[k * 6 + j];
            T[i * 6 + j] = v;
        }}
    for (i = 0; i < 6; ++i)
        for (j = 0; j < 6; ++j) {{
            v = C(0.0);
            for (k = 0; k < 6; ++k) v += T[i * 6 + k] * AD[j * 6 + k];
            P[i * 6 + j] = v + QN[i * 6 + j];
        }}
    for (i = 0; i < 6; ++i)
        for (j = 0; j < i; ++j)
            P[i * 6 + j] = P[j * 6 + i] = C(0.5) * (P[i * 6 + j] + P[j * 6 + i]);
    for (i = 0; i < {ny}; ++i) {{                       /* innovation */
        v = C(0.0);
        for (j = 0; j < 6; ++j) v += CM[i * 6 + j] * z[j];
        nu[i] = y[i] - (v + DM[i] * u + Y0[i]);
    }}
    for (i = 0; i < 6; ++i)                             /* P C^T */
        for (j = 0; j < {ny}; ++j) {{
            v = C(0.0);
            for (k = 0; k < 6; ++k) v += P[i * 6 + k] * CM[j * 6 + k];
            PCt[i * {ny} + j] = v;
        }}
    for (i = 0; i < {ny}; ++i)                          /* S = C P C^T + R */
        for (j = 0; j < {ny}; ++j) {{
            v = C(0.0);
            for (k = 0; k < 6; ++k) v += CM[i * 6 + k] * PCt[k * {ny} + j];
            S[i * {ny} + j] = v + RN[i * {ny} + j];
        }}
    gate(s, nu, S, PCt);                                /* a wild channel left out */
    for (i = 0; i < {ny}; ++i)
        for (j = 0; j < 6; ++j) Kt[i * 6 + j] = PCt[j * {ny} + i];
    solve(S, Kt);                                       /* K^T = S^-1 (P C^T)^T */
    for (i = 0; i < 6; ++i)
        for (j = 0; j < {ny}; ++j) K[i * {ny} + j] = Kt[j * 6 + i];
    for (i = 0; i < 6; ++i)                             /* I - K C */
        for (j = 0; j < 6; ++j) {{
            v = C(0.0);
            for (k = 0; k < {ny}; ++k) v += K[i * {ny} + k] * CM[k * 6 + j];
            IKH[i * 6 + j] = (i == j ? C(1.0) : C(0.0)) - v;
        }}
    for (i = 0; i < 6; ++i)                             /* (I - KC) P (I - KC)^T + K R K^T */
        for (j = 0; j < 6; ++j) {{
            v = C(0.0);
            for (k = 0; k < 6; ++k) v += IKH[i * 6 + k] * P[k * 6 + j];
            T[i * 6 + j] = v;
        }}
    for (i = 0; i < 6; ++i)
        for (j = 0; j < 6; ++j) {{
            up_real a = C(0.0), b = C(0.0);
            for (k = 0; k < 6; ++k) a += T[i * 6 + k] * IKH[j * 6 + k];
            for (k = 0; k < {ny}; ++k) {{
                up_real kr = C(0.0);
                int m;
                for (m = 0; m < {ny}; ++m) kr += K[i * {ny} + m] * RN[m * {ny} + k];
                b += kr * K[j * {ny} + k];
            }}
            s->P[i * 6 + j] = a + b;
        }}
    for (i = 0; i < 6; ++i)
        for (j = 0; j < i; ++j)
            s->P[i * 6 + j] = s->P[j * 6 + i] = C(0.5) * (s->P[i * 6 + j] + s->P[j * 6 + i]);
    for (i = 0; i < 6; ++i) {{
        v = C(0.0);
        for (j = 0; j < {ny}; ++j) v += K[i * {ny} + j] * nu[j];
        s->z[i] = z[i] + v;
    }}
    for (i = 0; i < 4; ++i) x_hat[i] = s->z[i];
}}
"""])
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

void up_estimator_step(up_state *s, const up_real y[UP_NY], up_real u, up_real x_hat[4]) {{
    up_real gyro = isfinite(y[2]) ? y[2] : s->rate + s->bias;
    up_real *P = s->P2;
    (void)u;
    s->rate = gyro - s->bias;
    s->angle += C(UP_DT) * s->rate;
    P[0] += C(UP_DT) * (C(UP_DT) * P[3] - P[1] - P[2] + QA);
    P[1] -= C(UP_DT) * P[3];
    P[2] -= C(UP_DT) * P[3];
    P[3] += QB * C(UP_DT);
    if (isfinite(y[0]) && isfinite(y[1])) {{
        up_real S = P[0] + RM, K0 = P[0] / S, K1 = P[2] / S;
        up_real innovation = UP_ATAN2(y[0], y[1]) - s->angle;
        up_real P00 = P[0], P01 = P[1];
        s->angle += K0 * innovation;
        s->bias += K1 * innovation;
        P[0] -= K0 * P00;
        P[1] -= K0 * P01;
        P[2] -= K1 * P00;
        P[3] -= K1 * P01;
    }}
    position(s, y);
    x_hat[0] = s->px; x_hat[1] = s->pv; x_hat[2] = s->angle; x_hat[3] = s->rate;
}}
"""
