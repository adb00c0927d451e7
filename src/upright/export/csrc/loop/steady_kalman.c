/* steady_kalman.c — part of upright (src/upright/export/csrc/loop), pasted into
   upright_loop.c after EST_NY (the filter's measurements), the model's arrays AD, BD, CM,
   DM, Y0 and the gain KG. */
void up_estimator_step(up_state *s, const up_real y[UP_NY], up_real u, up_real x_hat[4]) {
    up_real z[6], nu[EST_NY], v;
    int i, j;
    for (i = 0; i < 6; ++i) {
        v = C(0.0);
        for (j = 0; j < 6; ++j) v += AD[i * 6 + j] * s->z[j];
        z[i] = v + BD[i] * u;
    }
    for (i = 0; i < EST_NY; ++i) {
        v = C(0.0);
        for (j = 0; j < 6; ++j) v += CM[i * 6 + j] * z[j];
        nu[i] = y[i] - (v + DM[i] * u + Y0[i]);
    }
    for (i = 0; i < 6; ++i) {
        v = C(0.0);
        for (j = 0; j < EST_NY; ++j) v += KG[i * EST_NY + j] * nu[j];
        s->z[i] = z[i] + v;
    }
    for (i = 0; i < 4; ++i) x_hat[i] = s->z[i];
}
