"""An asymmetric squared error on v near obstacles: regress a low expectile of the expert's speed.

Why: under 0.15 m the expert stops in 30–63 % of the states and the policy in none (README,
stops 32–34): where the same inputs show the expert sometimes stopping and sometimes driving on,
squared error buys the conditional mean, and its fit on the rare stop frames costs the cruising
frames more than it gains (the close weights and a mixture head did not brake either). The
τ-expectile (Newey & Powell 1987) is the minimiser of E[|τ − 1(y < e)| (y − e)²]: τ = 0.5 is the
mean, τ < 0.5 leans toward the slower labels. Where the labels agree (cruising) every expectile is
that label, so the loss only moves the command where the expert itself is split: "if the expert
might stop here, go slower". ω is left as squared error.

The weights are scaled by 2, so τ = 0.5 is exactly the squared error the trainer uses without it.
"""
from __future__ import annotations

import math

import numpy as np
import torch


def check_tau(tau: float) -> float:
    """--v-expectile: a level in (0, 1); 0.5 = squared error."""
    if not (math.isfinite(tau) and 0.0 < tau < 1.0):
        raise ValueError(f"--v-expectile: expected a level in (0, 1) (0.5 = squared error), got {tau}")
    return float(tau)


def check_range(radius: float) -> float:
    """--v-expectile-range: a positive distance in metres, or inf (every frame)."""
    if math.isnan(radius) or radius <= 0:
        raise ValueError(f"--v-expectile-range: expected a positive distance in metres (inf: every frame), got {radius}")
    return float(radius)


def in_range(closest: np.ndarray, radius: float) -> np.ndarray:
    """[N] bool: the frames the expectile applies to (closest valid return under `radius`; every
    frame for inf, including frames with no return at all)."""
    closest = np.asarray(closest)
    if math.isinf(radius):
        return np.ones(closest.shape, bool)
    return closest < radius


def v_factors(pred_v: torch.Tensor, tgt_v: torch.Tensor, tau: float, mask: torch.Tensor) -> torch.Tensor:
    """The factor on each squared v error: 2(1 − τ) where the prediction is faster than the label,
    2τ where slower (a tie counts as slower: its error is 0 either way), 1 outside `mask`."""
    over = pred_v > tgt_v
    f = torch.where(over, torch.full_like(pred_v, 2.0 * (1.0 - tau)), torch.full_like(pred_v, 2.0 * tau))
    return torch.where(mask, f, torch.ones_like(f))


def apply(se: torch.Tensor, pred: torch.Tensor, tgt: torch.Tensor, tau: float, mask: torch.Tensor) -> torch.Tensor:
    """Squared errors [..., 2] (v, ω) with the v column reweighted; unchanged for τ = 0.5."""
    if tau == 0.5:
        return se
    f = v_factors(pred[..., 0].float(), tgt[..., 0].float(), tau, mask)
    return torch.stack([se[..., 0] * f, se[..., 1]], dim=-1)


def objective(pred: np.ndarray, tgt: np.ndarray, tau: float, mask: np.ndarray) -> float:
    """The training objective on a split (unweighted by the frame weights): the mean over frames
    and both outputs of the reweighted squared errors — `apply`'s rule, in float64."""
    p = torch.from_numpy(np.asarray(pred, np.float64))
    t = torch.from_numpy(np.asarray(tgt, np.float64))
    return float(apply((p - t) ** 2, p, t, tau, torch.from_numpy(np.asarray(mask, bool))).mean())
