/* retune.c — part of upright (src/upright/export/csrc/loop), pasted into an upright_loop.c
 * exported with --retune after its state feedback's K, OFFSET and U_EQ: up_retune and the
 * gains a tick on their way (as the runtime's GainRamp steps them: from + (done / ticks)
 * (to - from), then to). It follows up_state's k_from, k_to, k_done, k_ticks, k_set. */
/* where a retune has got to, in k: from + (done / ticks) (to - from), then to */
static void blended(const up_state *s, up_real k[4]) {
    int n;
    for (n = 0; n < 4; ++n)
        k[n] = s->k_done >= s->k_ticks ? s->k_to[n]
            : s->k_from[n] + ((up_real)s->k_done / (up_real)s->k_ticks)
                             * (s->k_to[n] - s->k_from[n]);
}

/* the gains this tick, in k: the design's, or up_retune's on their way */
static const up_real *gains(up_state *s, up_real k[4]) {
    if (!s->k_set) return K;
    if (s->k_done < s->k_ticks) s->k_done += 1;
    blended(s, k);
    return k;
}

int up_retune(up_state *s, const up_real k[4], int ticks) {
    int n;
    up_real now[4];
    const up_real *was = K;
    if (ticks < 1 || OFFSET != U_EQ) return 0;  /* a reference state of its own: not here */
    for (n = 0; n < 4; ++n) if (!isfinite(k[n])) return 0;
    if (s->k_set) {  /* from where the last retune has got to */
        blended(s, now);
        was = now;
    }
    for (n = 0; n < 4; ++n) {
        s->k_from[n] = was[n];
        s->k_to[n] = k[n];
    }
    s->k_done = 0;
    s->k_ticks = ticks;
    s->k_set = 1;
    return 1;
}
