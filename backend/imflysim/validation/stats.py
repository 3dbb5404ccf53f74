"""Error statistics of a comparison, as the paper prints them (its Figs. 7–8).

:class:`ErrorStats` is the minimum, maximum, mean and variance of an error series
(simulation − measurement). The variance is the sample variance (``ddof = 1``), the
definition that reproduces the dataset README's figure for the real aircraft's own
tracking error (23.07 deg² over 2,221 samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of one error series, in the series' unit (``unit`` names it)."""

    n: int
    min: float
    max: float
    mean: float
    variance: float
    rms: float
    unit: str = "deg"

    @staticmethod
    def of(errors, unit: str = "deg") -> ErrorStats:
        e = np.asarray(errors, dtype=float)
        if e.size < 2:
            raise ValueError(f"error statistics need at least 2 samples, got {e.size}")
        return ErrorStats(
            n=int(e.size),
            min=float(e.min()),
            max=float(e.max()),
            mean=float(e.mean()),
            variance=float(e.var(ddof=1)),
            rms=float(np.sqrt(np.mean(e * e))),
            unit=unit,
        )

    def as_dict(self) -> dict[str, float | int | str]:
        return {
            "n": self.n,
            "min": self.min,
            "max": self.max,
            "mean": self.mean,
            "variance": self.variance,
            "rms": self.rms,
            "unit": self.unit,
        }
