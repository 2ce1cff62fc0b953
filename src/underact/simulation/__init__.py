"""Closed-loop simulation: compiled fixed-step RK4 with streaming metrics."""

from .result import RunMetrics, SimulationResult
from .simulate import Disturbance, simulate

__all__ = ["simulate", "Disturbance", "SimulationResult", "RunMetrics"]
