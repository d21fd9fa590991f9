"""``torch.distributed`` helpers: who am I, how many are we, and does the batch split evenly.

Run data-parallel with ``torchrun --nproc_per_node=N script.py ...`` (gloo on
CPU, NCCL on CUDA); ``torchrun`` sets ``RANK``, ``WORLD_SIZE``,
``MASTER_ADDR`` and ``MASTER_PORT``, which :func:`init_distributed` reads.
"""

from __future__ import annotations

import os

import torch

from ..checks import check_int
from ..errors import ParameterError

__all__ = ["world", "init_distributed", "check_global_batch", "is_main"]


def world() -> tuple[int, int]:
    """``(rank, world_size)``: ``(0, 1)`` when no process group is initialised."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def is_main() -> bool:
    """Whether this process is rank 0 (the one that writes logs, pictures and checkpoints)."""
    return world()[0] == 0


def init_distributed(backend: str | None = None) -> tuple[int, int]:
    """Join the process group ``torchrun`` describes in the environment; a no-op for one process.

    Args:
        backend: ``"gloo"`` or ``"nccl"``; default NCCL when CUDA is available, gloo otherwise.

    Returns:
        ``(rank, world_size)``.
    """
    import torch.distributed as dist

    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1 or (dist.is_available() and dist.is_initialized()):
        return world()
    if not dist.is_available():  # pragma: no cover - every CPU/CUDA build has it
        raise ParameterError(f"WORLD_SIZE={size} but this torch build has no torch.distributed")
    if backend is None:
        backend = "nccl" if torch.cuda.is_available() else "gloo"
    dist.init_process_group(backend=backend)
    if backend == "nccl":
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    return world()


def check_global_batch(batch_size: int, world_size: int) -> int:
    """The per-process batch ``batch_size // world_size``.

    Raises:
        ParameterError: ``world_size`` does not divide ``batch_size`` (the
            processes would see different numbers of items and the averaged
            gradient would not be the global batch's).
    """
    batch_size = check_int(batch_size, "batch_size", minimum=1)
    world_size = check_int(world_size, "world_size", minimum=1)
    if batch_size % world_size:
        raise ParameterError(
            f"batch_size: expected a global batch divisible by the world size {world_size} "
            f"(each process takes batch_size / world_size items), got {batch_size}"
        )
    return batch_size // world_size
