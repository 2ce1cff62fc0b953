"""Closed-loop simulation: compiled fixed-step RK4 with streaming metrics, single or batched."""

from .engine import BatchResult, random_plants, simulate_batch
from .result import RunMetrics, SimulationResult
from .simulate import Disturbance, simulate

__all__ = ["simulate", "simulate_batch", "Disturbance", "SimulationResult", "RunMetrics",
           "BatchResult", "random_plants"]
