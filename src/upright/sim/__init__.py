"""sim: the sampled-data simulator — the tick, simulate and simulate_batch, the compiled engine,
the results and their metrics."""

from upright.sim.simulate import Scenario, simulate, simulate_batch

__all__ = ["Scenario", "simulate", "simulate_batch"]
