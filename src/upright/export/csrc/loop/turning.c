/* turning.c — part of upright (src/upright/export/csrc/loop): the start of the turning
   robot's upright_loop.c, its precision's functions and the helpers every block uses. */
#include <math.h>
#include "upright_loop.h"

#ifdef UP_USE_FLOAT
#define UP_FABS fabsf
#define UP_COPYSIGN copysignf
#define UP_COS cosf
#define UP_SIN sinf
#define UP_FMOD fmodf
#else
#define UP_FABS fabs
#define UP_COPYSIGN copysign
#define UP_COS cos
#define UP_SIN sin
#define UP_FMOD fmod
#endif
#define UP_INF ((up_real)INFINITY)
#define UP_NAN ((up_real)NAN)
#define UP_PI C(3.141592653589793)
#define C(v) ((up_real)(v))

static up_real clip(up_real v, up_real lo, up_real hi) {
    return v < lo ? lo : (v > hi ? hi : v);
}

/* the angle in [-pi, pi), as Python's (a + pi) % (2 pi) - pi */
static up_real wrap(up_real a) {
    up_real r = UP_FMOD(a + UP_PI, C(2.0) * UP_PI);
    if (r < C(0.0)) r += C(2.0) * UP_PI;
    return r - UP_PI;
}
