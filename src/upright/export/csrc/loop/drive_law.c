/* drive_law.c — part of upright (src/upright/export/csrc/loop): the turning robot's control
   law (the command shaper, the 6-state LQR and its feed-forward, the torques mixed),
   pasted into upright_loop.c after its gains and limits. */
static void law_reset(up_state *s) {
    s->law_started = 0;
    s->rx = C(0.0); s->rv = C(0.0); s->rpsi = C(0.0); s->rw = C(0.0);
}

/* balance first: the mean torque within the limit, the turn in what it leaves */
static void mix(const up_real u[2], up_real limit, up_real out[2]) {
    up_real mean = clip((u[0] + u[1]) / C(2.0), -limit, limit);
    up_real room = limit - UP_FABS(mean);
    up_real half = clip((u[1] - u[0]) / C(2.0), -room, room);
    out[0] = mean - half;
    out[1] = mean + half;
}

static void law_step(up_state *s, const up_real x[6], const up_real command[2],
                     up_real limit, up_real u[2]) {
    up_real v_goal, top, w_goal, fastest, a, alpha, spare, theta, tau, delta, ahead, rim, scale;
    up_real ref[6], e[6], uff[2], v[2];
    int speeding_up, i, j;
    if (!s->law_started) {  /* the reference starts at rest where the first estimate is */
        s->rx = x[0]; s->rv = C(0.0); s->rpsi = x[4]; s->rw = C(0.0);
#ifdef UP_USE_FLOAT
        s->rx = C(0.0); s->rpsi = C(0.0); s->last_x = x[0]; s->last_psi = x[4];
#endif
        s->law_started = 1;
    }
#ifdef UP_USE_FLOAT
    /* In float the reference's position and heading are kept as how far they are ahead of
       the estimate (rx - x, rpsi - psi: never beyond the leash), not from where the robot
       started: a float's step at 24 m is 2e-6 m, and the reference integrated there drifted
       from the double design's by 5e-3 of the duty over a 60 s circle. The estimate's own
       change since the last tick is exact (two floats this close subtract exactly). */
    s->rx -= x[0] - s->last_x;
    s->rpsi -= x[4] - s->last_psi;
    s->last_x = x[0]; s->last_psi = x[4];
    s->rx = clip(s->rx, -LEASH, LEASH);  /* the leash */
    ahead = wrap(s->rpsi);
    if (UP_FABS(ahead) > LEASH) s->rpsi = UP_COPYSIGN(LEASH, ahead);
#else
    s->rx = clip(s->rx, x[0] - LEASH, x[0] + LEASH);  /* the leash */
    ahead = wrap(s->rpsi - x[4]);
    if (UP_FABS(ahead) > LEASH) s->rpsi = x[4] + UP_COPYSIGN(LEASH, ahead);
#endif
    v_goal = clip(command[0], -MAX_SPEED, MAX_SPEED);  /* the command shaper */
    w_goal = clip(command[1], -MAX_YAW_RATE, MAX_YAW_RATE);
    rim = UP_FABS(v_goal) + SHAPER_B * UP_FABS(w_goal);  /* the outer wheel's speed */
    if (rim > MAX_SPEED) {  /* both give way, the arc kept */
        scale = MAX_SPEED / rim;
        v_goal = v_goal * scale;
        w_goal = w_goal * scale;
    }
    speeding_up = UP_FABS(v_goal) > UP_FABS(s->rv) && v_goal * s->rv >= C(0.0);
    spare = SHARE * (C(2.0) * limit) - UP_FABS(PER_SPEED * s->rv);
    spare = (spare > C(0.0) ? spare : C(0.0)) / UP_FABS(PER_ACCEL);
    top = speeding_up ? (MAX_ACCEL < spare ? MAX_ACCEL : spare) : MAX_ACCEL;
    fastest = UP_FABS(v_goal) > UP_FABS(s->rv) ? UP_FABS(v_goal) : UP_FABS(s->rv);
    if (fastest * UP_FABS(w_goal) > MAX_LATERAL)
        w_goal = UP_COPYSIGN(MAX_LATERAL / fastest, w_goal);
    a = clip((v_goal - s->rv) / C(UP_DT), -top, top);
    alpha = clip((w_goal - s->rw) / C(UP_DT), -MAX_YAW_ACCEL, MAX_YAW_ACCEL);
    s->rx += (s->rv + C(0.5) * a * C(UP_DT)) * C(UP_DT);
    s->rpsi += (s->rw + C(0.5) * alpha * C(UP_DT)) * C(UP_DT);
    s->rv += a * C(UP_DT);
    s->rw += alpha * C(UP_DT);
    theta = MI00 * (a - A11 * s->rv) + MI01 * (-A31 * s->rv);  /* the feed-forward */
    tau = MI10 * (a - A11 * s->rv) + MI11 * (-A31 * s->rv);
    delta = (alpha - A55 * s->rw) / B51;
    uff[0] = (tau - delta) / C(2.0);
    uff[1] = (tau + delta) / C(2.0);
    if (!USE_FEED_FORWARD) { theta = C(0.0); uff[0] = C(0.0); uff[1] = C(0.0); }
    ref[0] = s->rx; ref[1] = s->rv; ref[2] = theta; ref[3] = C(0.0);
    ref[4] = s->rpsi; ref[5] = s->rw;
    for (i = 0; i < 6; ++i) e[i] = x[i] - ref[i];
#ifdef UP_USE_FLOAT
    e[0] = -s->rx;  /* the reference is kept relative to the estimate */
    e[4] = -s->rpsi;
#endif
    e[4] = wrap(e[4]);
    for (j = 0; j < 2; ++j)
        v[j] = uff[j] - (K[j * 6] * e[0] + K[j * 6 + 1] * e[1] + K[j * 6 + 2] * e[2]
                         + K[j * 6 + 3] * e[3] + K[j * 6 + 4] * e[4] + K[j * 6 + 5] * e[5]);
    mix(v, limit, u);
}
