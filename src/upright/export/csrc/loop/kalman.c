/* kalman.c — part of upright (src/upright/export/csrc/loop), pasted into upright_loop.c
   after EST_NY (the filter's measurements), the model's arrays AD, BD, CM, DM, Y0, the
   noises QN, RN, and GATE_T and MAX_REJECTIONS. */
/* The outlier gate: channel i fails when its innovation is not finite or nu_i^2 > T S_ii. One
   failing channel is a wild sample and is left out of this update; two at once, or one
   failing again after MAX_REJECTIONS, is the model (a push): every finite channel is used. */
static void gate(up_state *s, up_real nu[EST_NY], up_real S[EST_NY * EST_NY],
                 up_real PCt[6 * EST_NY]) {
    int i, j, failing = 0, again = 0, model_wrong;
    for (i = 0; i < EST_NY; ++i)
        if (!(isfinite(nu[i]) && nu[i] * nu[i] <= GATE_T * S[i * EST_NY + i])) {
            ++failing;
            again = again || s->rejections[i] >= MAX_REJECTIONS;
        }
    model_wrong = failing >= 2 || again;
    for (i = 0; i < EST_NY; ++i) {
        int wild = !(nu[i] * nu[i] <= GATE_T * S[i * EST_NY + i]);
        if (!isfinite(nu[i]) || (wild && !model_wrong)) {
            for (j = 0; j < EST_NY; ++j) {
                S[i * EST_NY + j] = C(0.0);
                S[j * EST_NY + i] = C(0.0);
            }
            S[i * EST_NY + i] = C(1.0);
            for (j = 0; j < 6; ++j) PCt[j * EST_NY + i] = C(0.0);
            nu[i] = C(0.0);
            ++s->rejections[i];
        } else {
            s->rejections[i] = 0;
        }
    }
}

/* x = A^-1 b for the small symmetric S (Gaussian elimination, partial pivoting). */
static void solve(up_real A[EST_NY * EST_NY], up_real b[EST_NY * 6]) {
    int i, j, k, c, pivot;
    for (k = 0; k < EST_NY; ++k) {
        pivot = k;
        for (i = k + 1; i < EST_NY; ++i)
            if (UP_FABS(A[i * EST_NY + k]) > UP_FABS(A[pivot * EST_NY + k])) pivot = i;
        if (pivot != k) {
            for (j = 0; j < EST_NY; ++j) {
                up_real t = A[k * EST_NY + j]; A[k * EST_NY + j] = A[pivot * EST_NY + j];
                A[pivot * EST_NY + j] = t;
            }
            for (c = 0; c < 6; ++c) {
                up_real t = b[k * 6 + c]; b[k * 6 + c] = b[pivot * 6 + c]; b[pivot * 6 + c] = t;
            }
        }
        for (i = k + 1; i < EST_NY; ++i) {
            up_real f = A[i * EST_NY + k] / A[k * EST_NY + k];
            for (j = k; j < EST_NY; ++j) A[i * EST_NY + j] -= f * A[k * EST_NY + j];
            for (c = 0; c < 6; ++c) b[i * 6 + c] -= f * b[k * 6 + c];
        }
    }
    for (k = EST_NY - 1; k >= 0; --k) {
        for (c = 0; c < 6; ++c) {
            up_real v = b[k * 6 + c];
            for (j = k + 1; j < EST_NY; ++j) v -= A[k * EST_NY + j] * b[j * 6 + c];
            b[k * 6 + c] = v / A[k * EST_NY + k];
        }
    }
}

void up_estimator_step(up_state *s, const up_real y[UP_NY], up_real u, up_real x_hat[4]) {
    up_real z[6], T[36], P[36], S[EST_NY * EST_NY], PCt[6 * EST_NY], Kt[EST_NY * 6], K[6 * EST_NY];
    up_real IKH[36], nu[EST_NY], v;
    int i, j, k;
    for (i = 0; i < 6; ++i) {                          /* predict */
        v = C(0.0);
        for (j = 0; j < 6; ++j) v += AD[i * 6 + j] * s->z[j];
        z[i] = v + BD[i] * u;
    }
    for (i = 0; i < 6; ++i)
        for (j = 0; j < 6; ++j) {
            v = C(0.0);
            for (k = 0; k < 6; ++k) v += AD[i * 6 + k] * s->P[k * 6 + j];
            T[i * 6 + j] = v;
        }
    for (i = 0; i < 6; ++i)
        for (j = 0; j < 6; ++j) {
            v = C(0.0);
            for (k = 0; k < 6; ++k) v += T[i * 6 + k] * AD[j * 6 + k];
            P[i * 6 + j] = v + QN[i * 6 + j];
        }
    for (i = 0; i < 6; ++i)
        for (j = 0; j < i; ++j)
            P[i * 6 + j] = P[j * 6 + i] = C(0.5) * (P[i * 6 + j] + P[j * 6 + i]);
    for (i = 0; i < EST_NY; ++i) {                       /* innovation */
        v = C(0.0);
        for (j = 0; j < 6; ++j) v += CM[i * 6 + j] * z[j];
        nu[i] = y[i] - (v + DM[i] * u + Y0[i]);
    }
    for (i = 0; i < 6; ++i)                             /* P C^T */
        for (j = 0; j < EST_NY; ++j) {
            v = C(0.0);
            for (k = 0; k < 6; ++k) v += P[i * 6 + k] * CM[j * 6 + k];
            PCt[i * EST_NY + j] = v;
        }
    for (i = 0; i < EST_NY; ++i)                          /* S = C P C^T + R */
        for (j = 0; j < EST_NY; ++j) {
            v = C(0.0);
            for (k = 0; k < 6; ++k) v += CM[i * 6 + k] * PCt[k * EST_NY + j];
            S[i * EST_NY + j] = v + RN[i * EST_NY + j];
        }
    gate(s, nu, S, PCt);                                /* a wild channel left out */
    for (i = 0; i < EST_NY; ++i)
        for (j = 0; j < 6; ++j) Kt[i * 6 + j] = PCt[j * EST_NY + i];
    solve(S, Kt);                                       /* K^T = S^-1 (P C^T)^T */
    for (i = 0; i < 6; ++i)
        for (j = 0; j < EST_NY; ++j) K[i * EST_NY + j] = Kt[j * 6 + i];
    for (i = 0; i < 6; ++i)                             /* I - K C */
        for (j = 0; j < 6; ++j) {
            v = C(0.0);
            for (k = 0; k < EST_NY; ++k) v += K[i * EST_NY + k] * CM[k * 6 + j];
            IKH[i * 6 + j] = (i == j ? C(1.0) : C(0.0)) - v;
        }
    for (i = 0; i < 6; ++i)                             /* (I - KC) P (I - KC)^T + K R K^T */
        for (j = 0; j < 6; ++j) {
            v = C(0.0);
            for (k = 0; k < 6; ++k) v += IKH[i * 6 + k] * P[k * 6 + j];
            T[i * 6 + j] = v;
        }
    for (i = 0; i < 6; ++i)
        for (j = 0; j < 6; ++j) {
            up_real a = C(0.0), b = C(0.0);
            for (k = 0; k < 6; ++k) a += T[i * 6 + k] * IKH[j * 6 + k];
            for (k = 0; k < EST_NY; ++k) {
                up_real kr = C(0.0);
                int m;
                for (m = 0; m < EST_NY; ++m) kr += K[i * EST_NY + m] * RN[m * EST_NY + k];
                b += kr * K[j * EST_NY + k];
            }
            s->P[i * 6 + j] = a + b;
        }
    for (i = 0; i < 6; ++i)
        for (j = 0; j < i; ++j)
            s->P[i * 6 + j] = s->P[j * 6 + i] = C(0.5) * (s->P[i * 6 + j] + s->P[j * 6 + i]);
    for (i = 0; i < 6; ++i) {
        v = C(0.0);
        for (j = 0; j < EST_NY; ++j) v += K[i * EST_NY + j] * nu[j];
        s->z[i] = z[i] + v;
    }
    for (i = 0; i < 4; ++i) x_hat[i] = s->z[i];
}
