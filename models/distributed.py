"""Data-parallel training under ``torchrun``: one process per device, gloo on CPU, NCCL on GPU.

``torchrun`` sets ``RANK``, ``WORLD_SIZE`` and ``LOCAL_RANK`` for every process it starts; a
plain ``grasp train`` has none and runs as the one rank of a world of one, with no process
group at all. Rank 0 alone writes checkpoints, history and logs; the others compute.
"""

from __future__ import annotations

import atexit
import hashlib
import logging
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

__all__ = ["Ranks", "join", "weights_digest"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Ranks:
    """This process's place in the run."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def lead(self) -> bool:
        """The rank that writes files and logs progress."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1

    def barrier(self) -> None:
        if self.distributed:
            dist.barrier()

    def gather(self, value: str) -> list[str]:
        """``value`` from every rank, in rank order (a world of one: just this one)."""
        if not self.distributed:
            return [value]
        out: list[str | None] = [None] * self.world
        dist.all_gather_object(out, value)
        return [str(v) for v in out]


def join(device: str) -> tuple[Ranks, str]:
    """Join the process group ``torchrun`` describes in the environment; returns the ranks and device.

    On CUDA each rank takes the GPU of its local rank (``cuda:N``). Without ``torchrun``'s
    variables this is a world of one and nothing is initialised. The group is joined once per
    process and left at exit, so the folds of a cross-validation share it.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return Ranks(), device
    ranks = Ranks(int(os.environ["RANK"]), world, int(os.environ.get("LOCAL_RANK", "0")))
    if device == "cuda":
        torch.cuda.set_device(ranks.local_rank)
        device = f"cuda:{ranks.local_rank}"
    if not dist.is_initialized():
        if not ranks.lead:  # one log per run: the other ranks speak up only for warnings
            logging.getLogger().setLevel(logging.WARNING)
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
        atexit.register(dist.destroy_process_group)
        log.info("rank %d of %d on %s (%s)", ranks.rank, world, device, dist.get_backend())
    return ranks, device


def weights_digest(model: torch.nn.Module) -> str:
    """sha256 of every parameter: equal on all ranks unless they have drifted apart.

    Buffers are left out: each rank's BatchNorm running statistics move with its own share of the
    batch, and DistributedDataParallel overwrites them with rank 0's at every forward pass.
    """
    h = hashlib.sha256()
    for name, t in model.named_parameters():
        h.update(name.encode())
        h.update(t.detach().float().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()
