"""DD-PPO's plumbing (Wijmans et al. 2020; SPEC.md section 8): one process per rank, gradients
averaged by DistributedDataParallel, and straggler pre-emption through a shared counter.

A trainer launched by ``torchrun`` (``torch.distributed.run``) finds RANK, WORLD_SIZE,
LOCAL_RANK, MASTER_ADDR and MASTER_PORT in its environment; without them it is the only rank and
no process group is made. gloo serves the CPU, NCCL CUDA devices. Every blocking call has a
timeout (``BEYOND_DIST_TIMEOUT_S``, default 120 s), so a rank that never joins or that dies
mid-training ends the others with an error instead of a hang. Work that only rank 0 does and that
may outlast the timeout (validation) is waited for through the store, polled, never in a
collective (``StragglerCounter.wait_for``).
"""

from __future__ import annotations

import datetime
import os
import time
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Rank:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def launched_by_torchrun() -> bool:
    return all(k in os.environ for k in ("RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT"))


def collective_timeout_s() -> float:
    """Seconds a collective or a store call may wait: ``BEYOND_DIST_TIMEOUT_S``, default 120."""
    raw = os.environ.get("BEYOND_DIST_TIMEOUT_S", "120")
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not value > 0:
        raise ValueError(f"BEYOND_DIST_TIMEOUT_S must be a number of seconds > 0, got {raw!r}")
    return value


def init_distributed(device: torch.device, timeout_s: float | None = None) -> Rank:
    """Joins the process group torchrun set up (gloo on CPU, NCCL on CUDA), or returns rank 0 of 1."""
    timeout_s = collective_timeout_s() if timeout_s is None else timeout_s
    if not launched_by_torchrun():
        return Rank()
    rank, world = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
    local = int(os.environ.get("LOCAL_RANK", rank))
    if world == 1:
        return Rank(rank, world, local)
    backend = "nccl" if device.type == "cuda" else "gloo"
    timeout = datetime.timedelta(seconds=timeout_s)
    store = None
    if os.environ.get("TORCHELASTIC_USE_AGENT_STORE") == "True":
        # torchrun's store outlives a restart of the ranks, and the default rendezvous in it reads
        # the dead attempt's addresses (the restarted ranks then time out connecting to them):
        # each attempt forms its group in its own keys.
        attempt = os.environ.get("TORCHELASTIC_RESTART_COUNT", "0")
        agent = dist.TCPStore(os.environ["MASTER_ADDR"], int(os.environ["MASTER_PORT"]), is_master=False,
                              timeout=timeout)
        store = dist.PrefixStore(f"beyond_group_{attempt}", agent)
    try:
        dist.init_process_group(backend, rank=rank, world_size=world, timeout=timeout, store=store)
    except Exception as e:  # noqa: BLE001 - torch raises several kinds for a rendezvous that fails
        raise RuntimeError(f"rank {rank} of {world}: the process group did not form within {timeout_s:.0f} s "
                           f"({type(e).__name__}: {e})") from e
    return Rank(rank, world, local)


def close_distributed() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def preemption_threshold(world_size: int, sync_frac: float) -> int:
    """How many ranks must have finished their rollout before a rank still collecting stops
    (DD-PPO's pre-emption): ``ceil(sync_frac * world_size)``, but with ``sync_frac`` < 1 never all
    of them, so that in a small world (2 ranks: ceil(0.6 * 2) = 2, which no rank still collecting
    can ever see) a rank stops once the others are done. ``sync_frac`` 1: every rank collects its
    whole rollout (no pre-emption; runs repeat exactly). 1 rank: no pre-emption."""
    import math

    if world_size < 1 or not 0.0 < sync_frac <= 1.0:
        raise ValueError(f"need world_size >= 1 and sync_frac in (0, 1], got {world_size}, {sync_frac}")
    need = math.ceil(sync_frac * world_size)
    return need if sync_frac == 1.0 else max(1, min(need, world_size - 1))


class StragglerCounter:
    """How many ranks have finished collecting their rollout of an update (DD-PPO's pre-emption).

    The counter lives in torchrun's store (or, without torchrun's agent, in a TCPStore that rank 0
    hosts at MASTER_PORT + 1); each rank adds 1 to the
    update's own key when its rollout is complete, and a rank still collecting stops once
    ``preemption_threshold`` ranks are done (and it has its minimum of steps). One key per update, so
    no rank ever reads a counter another has reset."""

    def __init__(self, rank: Rank, timeout_s: float | None = None):
        timeout_s = collective_timeout_s() if timeout_s is None else timeout_s
        self.rank = rank
        self.store = None
        if rank.distributed:
            host, port, timeout = os.environ["MASTER_ADDR"], int(os.environ["MASTER_PORT"]), \
                datetime.timedelta(seconds=timeout_s)
            if os.environ.get("TORCHELASTIC_USE_AGENT_STORE") == "True":
                # torchrun's agent hosts a store at MASTER_PORT: every rank is a client of it
                store = dist.TCPStore(host, port, is_master=False, timeout=timeout)
            else:
                store = dist.TCPStore(host, port + 1, rank.world_size, rank.is_main, timeout)
            # torchrun's store outlives a restart of the ranks: each attempt counts in its own keys
            attempt = os.environ.get("TORCHELASTIC_RESTART_COUNT", "0")
            self.store = dist.PrefixStore(f"beyond_ddppo_{attempt}", store)

    def done(self, update: int) -> None:
        if self.store is not None:
            self.store.add(f"rollouts_done_{update}", 1)

    def count(self, update: int) -> int:
        return 0 if self.store is None else int(self.store.add(f"rollouts_done_{update}", 0))

    def signal(self, name: str) -> None:
        """Marks ``name`` done (rank 0, after work the others wait for)."""
        if self.store is not None:
            self.store.add(name, 1)

    def wait_for(self, name: str, poll_s: float = 0.2) -> None:
        """Returns once ``signal(name)`` has been called, however long that takes: each poll is a
        store call that answers at once, so no timeout runs while rank 0 validates."""
        while self.store is not None and int(self.store.add(name, 0)) == 0:
            time.sleep(poll_s)


def all_sum(values: list[float], rank: Rank, device: torch.device) -> list[float]:
    """The element-wise sum of ``values`` over the ranks (identity on one rank)."""
    t = torch.tensor(values, dtype=torch.float64, device=device)
    if rank.distributed:
        dist.all_reduce(t)
    return t.tolist()

