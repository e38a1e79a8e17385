"""Alias of :mod:`idcontrol.scenarios.stress` (the randomised closed-loop stress test), kept for old imports."""

from .scenarios.stress import (Config, Result, StressConfig, StressResult, main, run,  # noqa: F401
                               run_stress)

__all__ = ["StressConfig", "StressResult", "run_stress", "run", "main", "Config", "Result"]
