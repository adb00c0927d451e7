/* tilt_kalman.c — part of upright (src/upright/export/csrc/loop), pasted into
   upright_loop.c after QA, QB, RM and position(). */
void up_estimator_step(up_state *s, const up_real y[UP_NY], up_real u, up_real x_hat[4]) {
    up_real gyro = isfinite(y[2]) ? y[2] : s->rate + s->bias;
    up_real *P = s->P2;
    (void)u;
    s->rate = gyro - s->bias;
    s->angle += C(UP_DT) * s->rate;
    P[0] += C(UP_DT) * (C(UP_DT) * P[3] - P[1] - P[2] + QA);
    P[1] -= C(UP_DT) * P[3];
    P[2] -= C(UP_DT) * P[3];
    P[3] += QB * C(UP_DT);
    if (isfinite(y[0]) && isfinite(y[1])) {
        up_real S = P[0] + RM, K0 = P[0] / S, K1 = P[2] / S;
        up_real innovation = UP_ATAN2(y[0], y[1]) - s->angle;
        up_real P00 = P[0], P01 = P[1];
        s->angle += K0 * innovation;
        s->bias += K1 * innovation;
        P[0] -= K0 * P00;
        P[1] -= K0 * P01;
        P[2] -= K1 * P00;
        P[3] -= K1 * P01;
    }
    position(s, y);
    x_hat[0] = s->px; x_hat[1] = s->pv; x_hat[2] = s->angle; x_hat[3] = s->rate;
}
