"""actuate: from the command to what acts on the plant — saturation, DC motors on a battery,
the PWM mapper and the safety layer."""
