"""The paper's efficiency metric, with nothing heavier than numpy: the training loop and the
eval summary read it live, so importing it must not load the report's polars and scipy."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike


def return_per_kbit(discounted_return: ArrayLike, discounted_bits: ArrayLike) -> float:
    """Return per kbit, the ratio of means (paper eq. P1, η = R / C).

    ``η = mean(R) / (mean(C) / 1000)`` with ``R`` the discounted return and ``C`` the
    discounted bits of each episode. NaN when ``mean(C) = 0`` (nothing was sent, so η is
    undefined rather than infinite) or when there are no episodes.
    """
    r = np.asarray(discounted_return, dtype=np.float64).ravel()
    c = np.asarray(discounted_bits, dtype=np.float64).ravel()
    if r.size != c.size:
        raise ValueError(f"discounted_return has {r.size} values, discounted_bits {c.size}")
    if r.size == 0:
        return math.nan
    mean_kbit = float(c.mean()) / 1000.0
    if mean_kbit == 0.0:
        return math.nan
    return float(r.mean()) / mean_kbit
