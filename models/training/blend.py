"""Weight interpolation between a base and its fine-tune (WiSE-FT, Wortsman et al. 2022)."""

from __future__ import annotations

import torch

__all__ = ["interpolate_weights", "squared_distance"]


def interpolate_weights(
    base: dict[str, torch.Tensor], tuned: dict[str, torch.Tensor], share: float
) -> dict[str, torch.Tensor]:
    """``(1 - share) * base + share * tuned`` for every floating-point entry of two state dicts.

    A fine-tune on a handful of scenes moves the weights toward those scenes and away from other
    poses and other objects; a point between the two networks keeps much of both (the base and
    its fine-tune sit in one basin, so the straight line between them stays low in loss). BatchNorm
    statistics are floating-point buffers and are blended with the weights they normalise; integer
    buffers (BatchNorm's step counters) are the fine-tune's. ``share`` 1 is the fine-tune itself.
    """
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"the fine-tune's share of the weights must be in [0, 1], got {share}")
    if base.keys() != tuned.keys():
        raise ValueError(f"the networks differ: {sorted(base.keys() ^ tuned.keys())[:4]}")
    out = {}
    for name, t in tuned.items():
        b = base[name].to(t.device)
        out[name] = torch.lerp(b.to(t.dtype), t, share) if t.is_floating_point() else t.clone()
    return out


def squared_distance(base: torch.nn.Module, tuned: torch.nn.Module) -> float:
    """``||w_tuned - w_base||^2`` over the weights (not the BatchNorm statistics): how far a fine-tune
    moved, the quantity L2-SP charges (:func:`models.training.loss.l2_sp`)."""
    theirs = dict(base.named_parameters())
    with torch.no_grad():
        moved = (p.float() - theirs[n].float().to(p.device) for n, p in tuned.named_parameters())
        return float(sum(d.pow(2).sum() for d in moved))
