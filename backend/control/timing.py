"""Running statistics of control-loop durations (for ω̂ = 0.5·ω/(t̄ + σ_t))."""

from __future__ import annotations

import math


class LoopTimer:
    """Welford mean and standard deviation of loop durations.

    Args:
        initial_s: Value reported before the first sample [s] (the nominal period).
    """

    def __init__(self, initial_s: float) -> None:
        self.initial_s = float(initial_s)
        self.n = 0
        self._mean = 0.0
        self._m2 = 0.0

    def add(self, dt_s: float) -> None:
        """Record one loop duration [s]; non-positive or non-finite values are ignored."""
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            return
        self.n += 1
        d = dt_s - self._mean
        self._mean += d / self.n
        self._m2 += d * (dt_s - self._mean)

    @property
    def mean_s(self) -> float:
        """Mean loop time t̄ [s]."""
        return self._mean if self.n else self.initial_s

    @property
    def std_s(self) -> float:
        """Standard deviation σ_t [s] (0 before two samples)."""
        return math.sqrt(self._m2 / (self.n - 1)) if self.n > 1 else 0.0
