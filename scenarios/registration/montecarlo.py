"""Statistics of a figure over seeds (Monte Carlo sweeps, ``eyesim sweep --seeds``): the mean and
its 95 % Student t interval, the median and quartiles, a robust test for heavy tails (where
the mean misleads: registrations without CC that fail swing by mm from one seed to the next),
and what counts as a failed registration.
"""

from __future__ import annotations

import numpy as np

FAILED_TRE_UM = 500.0    # [µm] above every MFME of seed 000's Table 1 with CC (<= 356 µm)
OUTLIER_SD = 3.0         # robust SDs (1.4826 MAD) from a cell's median: an outlier
MEAN_SHIFT = 0.1         # ... that pulls the mean this share of the median away: a heavy tail
HEAVY_MIN_SEEDS = 5      # the fewest values a cell needs to call its tail heavy


def number(v) -> float:
    """``v`` as a float; NaN for None, text and other non-numbers."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def failed(row: dict) -> bool:
    """A failed registration: the run failed, its ICP stopped early, or it has no true TRE or
    one above FAILED_TRE_UM."""
    tre = number(row.get("tre_um"))
    return row.get("status") != "ok" or not np.isfinite(tre) or tre > FAILED_TRE_UM


def cell_stats(values: list) -> dict:
    """Over the finite ``values``: mean (key ""), "_ci95" (``ci95``), "_median", "_q1",
    "_q3" (NaN where there are none) and "_values", their count."""
    v = np.array([x for x in map(number, values) if np.isfinite(x)])
    if not len(v):
        nan = float("nan")
        return {"": nan, "_ci95": nan, "_median": nan, "_q1": nan, "_q3": nan, "_values": 0}
    q1, median, q3 = np.percentile(v, [25, 50, 75])
    return {"": float(v.mean()), "_ci95": ci95(v), "_median": float(median),
            "_q1": float(q1), "_q3": float(q3), "_values": int(len(v))}


def mean_ci_text(values: list, fmt=lambda v: f"{v:.1f}") -> str:
    """"mean ± 95 % half-width" over the finite ``values`` (the mean alone for one, "n/a" for
    none)."""
    s = cell_stats(values)
    if s["_values"] == 0:
        return "n/a"
    return fmt(s[""]) + ("" if not np.isfinite(s["_ci95"]) else f" ± {fmt(s['_ci95'])}")


def ci95(v: np.ndarray) -> float:
    """Half-width of the two-sided 95 % Student t confidence interval of the mean of ``v``
    (NaN for fewer than two values)."""
    from scipy.stats import t

    if len(v) < 2:
        return float("nan")
    return float(t.ppf(0.975, len(v) - 1) * np.std(v, ddof=1) / np.sqrt(len(v)))


def heavy_tail(values: list) -> bool:
    """Whether one cell's values have a heavy tail that misleads the mean: at least
    HEAVY_MIN_SEEDS finite values, one more than OUTLIER_SD robust SDs (1.4826 x the median
    absolute deviation) from the median, and the mean more than MEAN_SHIFT x |median| away
    from the median (a near-constant figure, such as the CD floor, has outliers by this test
    that move nothing)."""
    v = np.array([x for x in map(number, values) if np.isfinite(x)])
    if len(v) < HEAVY_MIN_SEEDS:
        return False
    median = np.median(v)
    spread = np.abs(v - median)
    outlier = spread.max() > OUTLIER_SD * 1.4826 * np.median(spread)
    return bool(outlier and abs(v.mean() - median) > MEAN_SHIFT * abs(median))


def statistics_note(heavy: dict) -> str:
    """What the cells of Table 1 are, and which columns are heavy-tailed."""
    names = {"tre_um": "true TRE", "mfme_um": "MFME", "cd_um": "CD", "cd_floor_um": "CD floor"}
    which = [f"{names[f]} {'CC' if t == 'with_cc' else 'w/o CC'}"
             for (f, t), h in heavy.items() if h]
    tails = ("median (IQR) for the heavy-tailed " + ", ".join(which) if which else
             "no column heavy-tailed")
    return ("seeds: runs without / with CC. Over several seeds a cell is the mean ± the "
            "half-width of its 95 % Student t confidence interval, or the median (IQR) where "
            f"the column is heavy-tailed (in a cell of at least {HEAVY_MIN_SEEDS} seeds, a "
            f"seed more than {OUTLIER_SD:g} robust SDs, 1.4826 MAD, from the median, with the "
            f"mean more than {MEAN_SHIFT:.0%} of the median away from it): {tails}. failed: "
            f"runs that failed, stopped ICP early or end with a true TRE above "
            f"{FAILED_TRE_UM:.0f} µm.")
