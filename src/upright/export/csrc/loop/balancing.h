/* balancing.h — part of upright (src/upright/export/csrc/loop): the balancing robot's
   upright_loop.h after its generated constants (UP_NY and the rest). */
typedef struct {
    up_real z[6];        /* Kalman filter: [x, x_dot, theta, theta_dot, gyro bias, force] */
    up_real P[36];       /* its covariance, row-major */
    int rejections[UP_NY];  /* the gate: how many times in a row each channel was left out */
    up_real angle, bias, rate, P2[4], px, pv;  /* TiltKalman and its encoder position */
    up_real integral, y_prev, d_rate;          /* PID */
    int has_prev;
    up_real voltage, speed;                    /* PWM mapper: battery (V), wheel speed (rad/s) */
    up_real t, over, calm, battery;            /* safety layer (s, s, s, V) */
    int tripped, trips;
    up_real x0[4], believed;                   /* the loop */
    int started;
    up_real ref[4];                            /* the reference state (up_reference) */
    int has_ref;
#ifdef UP_RETUNE
    up_real k_from[4], k_to[4];                /* new gains (up_retune) and the way to them */
    int k_done, k_ticks, k_set;
#endif
} up_state;

/* Start: the estimate at x0, the controller, PWM mapper and safety layer reset. */
void up_reset(up_state *s, const up_real x0[4]);
/* One estimator step: predict with the input u believed applied over the last period, update
   with y; x_hat = the estimate. */
void up_estimator_step(up_state *s, const up_real y[UP_NY], up_real u, up_real x_hat[4]);
/* A battery-voltage reading (V) for the PWM mapper and the safety layer. */
void up_measure(up_state *s, up_real battery_voltage);
/* The command for x_hat (the safety layer, the PWM mapper and the control law). */
up_real up_controller_step(up_state *s, const up_real x_hat[4]);
/* What the estimator is told the command gave (the motors' torque at the speed mapped, or the
   command within the actuator's bounds). */
up_real up_expected_input(const up_state *s, up_real command);
/* The reference state r the state feedback regulates to from now on (u = u_eq - K (x - r));
   NULL: the design's own. A PID keeps its setpoint. */
void up_reference(up_state *s, const up_real r[4]);
#ifdef UP_RETUNE
/* New state-feedback gains while it runs, reached over `ticks` ticks (each tick's K a
   1/ticks step from the gains it had: a bumpless transfer), until the next up_reset: 1, or 0
   where they cannot be taken (not a state feedback to the origin, a non-finite gain, ticks < 1). */
int up_retune(up_state *s, const up_real k[4], int ticks);
#endif
/* One tick of the loop: estimate (x_hat = x0 on the first), measure, control. */
up_real up_step(up_state *s, const up_real y[UP_NY], up_real battery_voltage, up_real x_hat[4]);
