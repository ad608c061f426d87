"""Verdicts from an interval: the difference of two settings' means over their seeds, with Welch's t
confidence interval, and what it lets a table say ("held", "did not hold", "not distinguishable").

Welch's interval does not assume the two settings' seed variances are equal: for seeds ``a`` (n_a values)
and ``b`` (n_b values) the difference of means ``d = mean(a) − mean(b)`` has standard error
``se = sqrt(s_a²/n_a + s_b²/n_b)`` and Welch–Satterthwaite degrees of freedom
``ν = se⁴ / ((s_a²/n_a)²/(n_a − 1) + (s_b²/n_b)²/(n_b − 1))``; the interval is ``d ± t_{ν, 1−α/2} · se``.
It needs two seeds of each setting; with fewer there is no estimate of noise and no verdict.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass

from scipy.stats import t as student_t

#: The interval's confidence level.
LEVEL = 0.95


@dataclass(frozen=True)
class Difference:
    """``mean(a) − mean(b)`` with its interval (``low``, ``high``; None with fewer than two seeds a side)."""

    diff: float
    low: float | None
    high: float | None
    n_a: int
    n_b: int
    level: float = LEVEL

    @property
    def has_interval(self) -> bool:
        return self.low is not None and self.high is not None

    def verdict(self) -> str:
        """``held`` where the whole interval is above 0 (``a`` is better), ``did not hold`` where it is below,
        else ``not distinguishable at K seeds`` (also where there is no interval)."""
        if self.has_interval and self.low > 0:
            return "held"
        if self.has_interval and self.high < 0:
            return "did not hold"
        seeds = f"{self.n_a}" if self.n_a == self.n_b else f"{self.n_a} and {self.n_b}"
        return f"not distinguishable at {seeds} seed{'s' if max(self.n_a, self.n_b) > 1 else ''}"

    def text(self, spec: str = ".2f") -> str:
        """``+0.57 [+0.21, +0.93]`` (the difference and its 95% interval), or the difference alone."""
        if not self.has_interval:
            return f"{self.diff:+{spec}} (no interval: one seed)"
        return f"{self.diff:+{spec}} [{self.low:+{spec}}, {self.high:+{spec}}]"


def welch_interval(a: Sequence[float], b: Sequence[float], level: float = LEVEL) -> Difference:
    """Welch's ``level`` confidence interval of ``mean(a) − mean(b)``.

    Args:
        a, b: each setting's values over its seeds (at least one each).

    Returns:
        The difference with its interval; ``low``/``high`` None when a side has a single value. Where both
        sides' values are each all equal (no spread at all), the interval is the difference itself.
    """
    if not a or not b:
        raise ValueError("welch_interval needs at least one value on each side")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    diff = statistics.fmean(a) - statistics.fmean(b)
    if len(a) < 2 or len(b) < 2:
        return Difference(diff, None, None, len(a), len(b), level)
    va, vb = statistics.variance(a) / len(a), statistics.variance(b) / len(b)
    se = math.sqrt(va + vb)
    if se == 0.0:
        return Difference(diff, diff, diff, len(a), len(b), level)
    dof = (va + vb) ** 2 / ((va * va / (len(a) - 1) if va else 0.0) + (vb * vb / (len(b) - 1) if vb else 0.0))
    half = float(student_t.ppf(0.5 + level / 2, dof)) * se
    return Difference(diff, diff - half, diff + half, len(a), len(b), level)
