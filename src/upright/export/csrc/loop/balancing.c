/* balancing.c — part of upright (src/upright/export/csrc/loop): the start of the balancing
   robot's upright_loop.c, its precision's functions and the helpers every block uses. */
#include <math.h>
#include "upright_loop.h"

#ifdef UP_USE_FLOAT
#define UP_FABS fabsf
#define UP_ATAN2 atan2f
#define UP_COPYSIGN copysignf
#define UP_INF ((up_real)INFINITY)
#else
#define UP_FABS fabs
#define UP_ATAN2 atan2
#define UP_COPYSIGN copysign
#define UP_INF ((up_real)INFINITY)
#endif
#define UP_NAN ((up_real)NAN)
#define C(v) ((up_real)(v))

static up_real clip(up_real v, up_real lo, up_real hi) {
    return v < lo ? lo : (v > hi ? hi : v);
}
