/* guard.c — part of upright (src/upright/export/csrc/loop), pasted into every upright_loop.c
 * with a safety layer: its state machine (upright.actuate.safety.Safety), one for both
 * robots; each loop cuts its own outputs around it. It follows up_state (t, over, calm,
 * battery, tripped, trips), C(), UP_DT and the constants CUTOFF, HOLD (rad, s: the tilt that
 * trips and for how long), REARM_TILT, REARM_TIME (rad, s: held near upright that long, it
 * re-arms) and LOW_BATTERY (V; 0: none). */
/* The motors off: latched until held near upright for REARM_TIME. */
static void guard_trip(up_state *s) {
    s->tripped = 1;
    s->calm = C(0.0);
    s->trips += 1;
}

/* One tick's check before the command, |theta| = tilt: 1 when the motors may run this tick,
   0 when they stay off (tripped now, or still waiting to re-arm). */
static int guard_allows(up_state *s, up_real tilt) {
    s->t += C(UP_DT);
    if (s->tripped) {
        s->calm = tilt <= REARM_TILT ? s->calm + C(UP_DT) : C(0.0);
        if (s->calm >= REARM_TIME && s->battery >= LOW_BATTERY) s->tripped = 0;
        return 0;
    }
    s->over = tilt > CUTOFF ? s->over + C(UP_DT) : C(0.0);
    if (s->over > HOLD || s->battery < LOW_BATTERY) {
        guard_trip(s);
        return 0;
    }
    return 1;
}

static void guard_clear(up_state *s) {
    s->tripped = 0; s->trips = 0;
    s->t = C(0.0); s->over = C(0.0); s->calm = C(0.0);
}
