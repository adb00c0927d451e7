"""sense: what the robot measures — sensor descriptions (IMU, encoders, faults) and the sampler
that reads them from a simulated robot's true state."""
