"""The robot's loop in real time: a fixed-rate runtime, its clocks, the hardware abstraction,
the simulated robot behind it, and the crash-safe telemetry log."""

from upright.runtime.clock import Clock, RealClock, VirtualClock
from upright.runtime.hal import Backend, HardwareBackend, SensorTimeoutError
from upright.runtime.loop import Runtime, RuntimeRun, Watchdog
from upright.runtime.simulated import SimulatedBackend
from upright.runtime.telemetry import Telemetry, TelemetryLog, read_log

__all__ = ["Backend", "Clock", "HardwareBackend", "RealClock", "Runtime", "RuntimeRun",
           "SensorTimeoutError", "SimulatedBackend", "Telemetry", "TelemetryLog", "VirtualClock",
           "Watchdog", "read_log"]
