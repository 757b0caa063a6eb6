"""The per-pixel statistical test for stochastic targets (docs/design.md, "The judge").

A Monte-Carlo renderer's pixel is a random variable. With a box pixel filter, its
expectation is the pixel's integral

    I(x, y) = ∫∫_pixel L(u, v) du dv        (u, v in pixel units, the pixel of area 1)

of the radiance L that the reference evaluates at single points. So the test has two parts:

**The expectation** ``I`` and its *allowance* (the midpoint rule's error bound and an
arithmetic floor) come from :mod:`renderconf.expectation.statistical`.

**The test.** The target returns ``K`` independent renders (its frame's ``samples``, each
the mean of its own samples per pixel). Per pixel and channel, with ``m`` their mean and
``se = sd/√K`` the standard error of ``m`` (``sd`` the sample standard deviation), the
hypothesis "the expectation lies within the allowance of ``I``" is rejected when

    t = max(|m − I| − allowance, 0) / se  >  t_crit,

``t_crit`` the two-sided Student-t quantile with ``K − 1`` degrees of freedom at level
``α / N`` for ``N`` tested pixel-channels (Bonferroni: the chance that a correct renderer
has *any* pixel rejected is at most ``α``). A pixel without noise (``se = 0``, e.g. lit by
delta lights alone) is rejected by any excess over its allowance. The renders' means are
taken as normally distributed (central limit theorem over the samples of each render).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from renderconf.judge.numbers import EXAMPLES, num, xy_list
from renderconf.model.frame import Expectation

Array = np.ndarray

#: the family-wise error rate: the chance that a correct renderer fails the test
ALPHA = 1e-3


def critical_value(dof: int, tests: int, alpha: float = ALPHA) -> float:
    """Two-sided Student-t quantile with ``dof`` degrees of freedom at level
    ``alpha / tests`` (Bonferroni): ``t`` with ``P(|T| > t) = alpha / tests``. By the
    symmetry of T the upper quantile at ``q`` is minus the lower one, ``−F⁻¹(q)``, with
    ``F⁻¹`` SciPy's ``special.stdtrit`` (what ``scipy.stats.t.isf`` computes, without
    importing ``scipy.stats``: a third of a second in every process that judges)."""
    from scipy import special

    return float(-special.stdtrit(dof, alpha / (2.0 * tests)))


def test(samples: Array, expected: Expectation, alpha: float = ALPHA
         ) -> tuple[dict[str, Any], Array]:
    """The test of the module docstring on ``samples`` (K×H×W×3, linear, K independent
    renders) against ``expected``: its metrics and the H×W map of ``t`` (the largest over
    the channels; infinite where a noise-free pixel exceeds its allowance)."""
    x = np.asarray(samples, dtype=np.float64)[..., :3]
    k = x.shape[0]
    m = x.mean(axis=0)
    se = x.std(axis=0, ddof=1) / np.sqrt(k)
    excess = np.maximum(np.abs(m - expected.mean) - expected.allowance, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(excess > 0, excess / se, 0.0)  # excess/0 = inf: rejected
    crit = critical_value(k - 1, t.size, alpha)
    rejected = (t > crit).any(axis=-1)
    tmap = t.max(axis=-1)
    metrics: dict[str, Any] = {
        "renders": int(k), "supersampling": expected.s, "alpha": alpha,
        "tested": int(t.size), "critical_t": crit, "edge_pixels": int(expected.edge.sum()),
        "rejected": int(rejected.sum()), "examples": xy_list(rejected, EXAMPLES),
        "max_t": num(tmap.max())}
    # the worst: among noise-free rejections (t infinite) the largest excess, else the
    # largest t
    score = np.where(np.isinf(t), excess, -np.inf) if np.isinf(t).any() else t
    y, xx, c = (int(i) for i in np.unravel_index(np.argmax(score), score.shape))
    metrics["worst"] = {"x": xx, "y": y, "channel": "RGB"[c], "mean": float(m[y, xx, c]),
                        "se": float(se[y, xx, c]), "expected": float(expected.mean[y, xx, c]),
                        "allowance": float(expected.allowance[y, xx, c]),
                        "t": num(t[y, xx, c]),
                        "edge": bool(expected.edge[y, xx])}
    return metrics, tmap.astype(np.float32)
