"""Process-group helpers for ``torchrun`` (PyTorch DDP): NCCL on GPUs, gloo on CPU; a plain single process
when ``WORLD_SIZE`` is unset or 1."""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import timedelta

import torch
import torch.distributed as dist

from tolid_sim.errors import UserError

__all__ = ["DistEnv", "init_distributed", "shutdown_distributed", "all_reduce_mean", "env_rank"]


@dataclass(frozen=True)
class DistEnv:
    """Where this process runs: ``rank`` of ``world_size``, ``local_rank`` on its machine, ``device``."""

    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    backend: str | None

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def env_rank() -> int:
    """This process' rank from the ``torchrun`` environment (0 outside torchrun)."""
    return int(os.environ.get("RANK", "0"))


def init_distributed(device: str = "auto", timeout_s: float = 1800.0) -> DistEnv:
    """Initialise the process group from the ``torchrun`` environment (``RANK``, ``WORLD_SIZE``,
    ``LOCAL_RANK``, ``MASTER_ADDR``, ``MASTER_PORT``) and pick the device: ``cuda:LOCAL_RANK`` when CUDA is
    available (or asked for), else the CPU."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = env_rank()
    local = int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
    if use_cuda and not torch.cuda.is_available():
        raise UserError("device=cuda but no CUDA device is available")
    dev = torch.device(f"cuda:{local}") if use_cuda else torch.device("cpu")
    if use_cuda:
        torch.cuda.set_device(dev)
    backend = None
    if world > 1:
        backend = "nccl" if use_cuda else "gloo"
        if not dist.is_initialized():
            kwargs = {"device_id": dev} if use_cuda else {}
            dist.init_process_group(backend, timeout=timedelta(seconds=timeout_s), **kwargs)
    return DistEnv(rank, world, local, dev, backend)


def shutdown_distributed() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def all_reduce_mean(values: torch.Tensor) -> torch.Tensor:
    """Mean over the processes (a copy; the input itself when not distributed)."""
    if not (dist.is_available() and dist.is_initialized()):
        return values
    out = values.clone()
    dist.all_reduce(out, op=dist.ReduceOp.SUM)
    return out / dist.get_world_size()
