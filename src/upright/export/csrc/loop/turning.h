/* turning.h — part of upright (src/upright/export/csrc/loop): the turning robot's
   upright_loop.h after its generated constants (UP_NY and the rest). */
typedef struct {
    up_real z[6];        /* the pitch Kalman filter: [x, x_dot, theta, theta_dot, bias, force] */
    up_real P[36];       /* its covariance, row-major */
    int rejections[UP_NP];  /* its gate */
    up_real xe[6], gyro_z_bias, pose[2];       /* odometry: the estimate, X and Y (m) */
    up_real origin, enc_origin;                /* float: where x and the encoders count from */
    up_real wheels;                            /* the heading the wheels gave last */
    int heading_rejections;
    up_real rx, rv, rpsi, rw;                  /* the command shaper's reference */
    up_real last_x, last_psi;                  /* float: the estimate rx, rpsi are kept from */
    int law_started;
    up_real voltage, speeds[2];                /* PWM mapper: battery (V), wheel speeds */
    up_real t, over, calm, battery;            /* safety layer (s, s, s, V) */
    int tripped, trips;
    up_real x0[6], believed[2];                /* the loop */
    int started;
} up_state;

/* Start: the estimate at x0 (the pose at the origin), the controller, mapper and safety reset. */
void up_reset(up_state *s, const up_real x0[6]);
/* One estimator step, told the wheel torques u (N*m) believed applied over the last period. */
void up_estimator_step(up_state *s, const up_real y[UP_NY], const up_real u[2],
                       up_real x_hat[6]);
/* A battery-voltage reading (V) for the PWM mapper and the safety layer. */
void up_measure(up_state *s, up_real battery_voltage);
/* The duties for x_hat and the command [speed, yaw_rate]. */
void up_controller_step(up_state *s, const up_real x_hat[6], const up_real command[2],
                        up_real duty[2]);
/* The torques the estimator is told the duties gave (each wheel's, at its speed). */
void up_expected_input(const up_state *s, const up_real duty[2], up_real torque[2]);
/* One tick of the loop: estimate (x_hat = x0 on the first), measure, control. */
void up_step(up_state *s, const up_real y[UP_NY], up_real battery_voltage,
             const up_real command[2], up_real x_hat[6], up_real duty[2]);
/* The dead-reckoned position on the floor (m). */
void up_pose(const up_state *s, up_real pose[2]);
