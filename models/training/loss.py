"""The training loss: smooth L1 per head, balanced between grasp pixels and the rest."""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["grasp_loss", "l2_sp"]


def grasp_loss(
    pred: tuple[torch.Tensor, ...],
    y: torch.Tensor,
    width_weight: float = 1.0,
    standing: torch.Tensor | None = None,
    object_negatives: float = 0.0,
    negatives: float = 0.0,
) -> torch.Tensor:
    """Smooth L1 per head, balanced between grasp pixels and the rest.

    ~99 % of target pixels are "no grasp". Averaged over the whole map, quality learns to be 0
    everywhere and angle/width learn a constant long before they learn the objects; so quality
    weighs grasp and background pixels equally, and angle and width are judged only where a grasp
    is marked (the only pixels decoding reads them at).

    Width targets (opening / 100 px) spread by only ~0.08 around 0.2, so in smooth L1's quadratic
    range their gradient is a tenth of the other heads': with weight 1 the trained width head is
    nearly constant (std 0.027 against the targets' 0.084, correlation 0.3 even on training
    pixels). ``width_weight`` scales that term back up.

    Averaged over every background pixel, a false grasp on an object is nearly free: a hair
    brush's bristle head is ~300 of ~50,000 background pixels, so the trained network keeps
    quality 1.0 there although no label covers it, and the top-1 grasp lands on it.
    ``object_negatives`` adds a term averaged over the unlabelled pixels that ``standing`` marks
    (height above the support from the input's depth channel), which weighs those pixels as much
    as the whole empty table. ``negatives`` does the same on the centres of rectangles labelled
    as failing grasps (Cornell's ``cneg``, an operator's "bad" mark), where no positive covers them.

    A batch may hold no positive pixel (scenes labelled only with failures, a robot's missed
    attempts): then the grasp-pixel terms are left out and the negatives' terms still count.

    A sample whose sixth target plane is set is labelled only where a robot tried (an outcomes
    scene: one success marks one good grasp, not every other one bad): its unlabelled pixels on
    the objects (``standing``; every unlabelled pixel where ``standing`` is None) are not known, so
    neither the background term nor the object negatives push them to 0. Its table still is.
    """
    q, cos2, sin2, width = (p[:, 0].float() for p in pred)
    mask = y[:, 0] > 0
    unknown = _not_known(y, mask, standing)
    background = ~mask & ~unknown
    loss = F.smooth_l1_loss(q[background], y[:, 0][background]) if background.any() else q.sum() * 0.0
    if mask.any():
        heads = ((0, q, 1.0), (1, cos2, 1.0), (2, sin2, 1.0), (3, width, width_weight))
        loss = loss + sum(w * F.smooth_l1_loss(p[mask], y[:, i][mask]) for i, p, w in heads)
    if object_negatives and standing is not None:
        unlabelled = standing & ~mask & ~unknown
        if unlabelled.any():
            loss = loss + object_negatives * F.smooth_l1_loss(q[unlabelled], y[:, 0][unlabelled])
    failing = (y[:, 4] > 0) & ~mask if negatives and y.shape[1] > 4 else None
    if failing is not None and failing.any():
        loss = loss + negatives * F.smooth_l1_loss(q[failing], torch.zeros_like(q[failing]))
    return loss


def _not_known(y: torch.Tensor, mask: torch.Tensor, standing: torch.Tensor | None) -> torch.Tensor:
    """The pixels of partially labelled samples (target plane 5) whose quality nobody knows."""
    if y.shape[1] <= 5:
        return torch.zeros_like(mask)
    partial = y[:, 5] > 0
    return partial & ~mask & (standing if standing is not None else torch.ones_like(mask))


def l2_sp(params: list[torch.Tensor], anchors: list[torch.Tensor]) -> torch.Tensor:
    """``||w - w_base||^2`` summed over the trained weights (L2-SP, Li et al. 2018).

    Weight decay pulls a fine-tune's weights toward zero, which a network trained from scratch
    never was; pulling them toward the base instead keeps what the base learnt from every other
    object while a handful of scenes is fitted.
    """
    return sum((p.float() - a).pow(2).sum() for p, a in zip(params, anchors, strict=True))
