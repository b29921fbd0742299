"""Where this process trains: its DDP rank (if any), its device, and the few collectives the
trainer needs.

Under ``torchrun`` (RANK/WORLD_SIZE set) the trainer joins the process group (nccl on CUDA, gloo
on CPU). Every collective here is a no-op in a single process, so the trainer calls them
unconditionally and all ranks take the same decisions in the same order.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

from cprpn.errors import ConfigError


@dataclass
class Dist:
    """This process's place in the run (a single process is rank 0 of 1)."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0
    owns_group: bool = False  # we initialised the process group (so we destroy it)

    @property
    def main(self) -> bool:
        """Rank 0: the only process that writes files and prints."""
        return self.rank == 0

    @property
    def active(self) -> bool:
        """More than one process: collectives really communicate."""
        return self.world > 1


def wants_cuda(device: str) -> bool:
    """Whether ``TrainConfig.device`` selects CUDA here (ConfigError if asked for and absent)."""
    if device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device 'cuda' requested but CUDA is not available")
    return device == "cuda" or (device == "auto" and torch.cuda.is_available())


def setup_dist(want_cuda: bool) -> Dist:
    """Join the torchrun process group when WORLD_SIZE > 1 (reusing one already initialised)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist()
    rank = int(os.environ["RANK"])
    local = int(os.environ.get("LOCAL_RANK", rank))
    owns = False
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if want_cuda else "gloo")
        owns = True
    return Dist(rank, world, local, owns)


def teardown_dist(d: Dist) -> None:
    """Leave the process group if this trainer created it."""
    if d.owns_group:
        dist.destroy_process_group()


def setup_device(want_cuda: bool, d: Dist) -> torch.device:
    """The device of this rank, with the numeric settings the trainer runs under."""
    if want_cuda:
        torch.cuda.set_device(d.local_rank)
        # fixed 480 x 480 inputs: let cuDNN pick kernels; TF32 matmuls (CUDA runs are not
        # bit-reproducible anyway)
        torch.backends.cudnn.benchmark = True
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
        return torch.device("cuda", d.local_rank)
    # Denormal floats (tiny activations/gradients late in training) are ~100x slower on x86
    # CPUs; flushing them to zero costs no accuracy that matters here.
    torch.set_flush_denormal(True)
    return torch.device("cpu")


def _all_reduce(values: list[float], d: Dist, device: torch.device,
                op: dist.ReduceOp) -> list[float]:
    if not d.active:
        return values
    t = torch.tensor(values, dtype=torch.float64, device=device)
    dist.all_reduce(t, op=op)
    return t.tolist()


def all_max(values: list[float], d: Dist, device: torch.device) -> list[float]:
    """Element-wise maximum over ranks (a flag raised on any rank is raised on all)."""
    return _all_reduce(values, d, device, dist.ReduceOp.MAX)


def all_sum(values: list[float], d: Dist, device: torch.device) -> list[float]:
    """Element-wise sum over ranks (sharded validation counts)."""
    return _all_reduce(values, d, device, dist.ReduceOp.SUM)


def gather_objects(obj: Any, d: Dist) -> list[Any]:
    """Every rank's ``obj``, in rank order, on every rank."""
    if not d.active:
        return [obj]
    out: list[Any] = [None] * d.world
    dist.all_gather_object(out, obj)
    return out


def broadcast_buffers(model: torch.nn.Module, d: Dist) -> None:
    """Give every rank rank 0's buffers (BatchNorm running statistics: DDP keeps rank 0's)."""
    if d.active:
        for b in model.buffers():
            dist.broadcast(b, 0)
