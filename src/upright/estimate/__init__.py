"""estimate: from measurements to x̂ — complementary filter, TiltKalman, the Kalman filters and
the EKF, with their compiled steps."""
