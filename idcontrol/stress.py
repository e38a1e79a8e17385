"""Alias of :mod:`idcontrol.scenarios.stress` (the randomised closed-loop stress test), kept for old imports."""

from .scenarios.stress import Config, Result, StressConfig, StressResult, main, run, run_stress  # noqa: F401

__all__ = ["StressConfig", "StressResult", "run_stress", "run", "main", "Config", "Result"]
