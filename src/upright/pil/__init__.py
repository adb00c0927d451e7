"""Processor-in-the-loop: the exported sketch on a simulated microcontroller (simavr)."""
