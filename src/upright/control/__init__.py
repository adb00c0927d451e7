"""control: analysis (modes, controllability), design (lqr, dlqr, place, bryson) and the
controllers (state feedback, PID, cascade)."""
