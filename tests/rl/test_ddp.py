"""ppo_update under DistributedDataParallel (2 CPU processes, gloo), as DD-PPO will run it:
ranks pre-empted at different rollout lengths stay in lockstep, and a NaN on one rank makes
every rank raise instead of leaving the others waiting in the all-reduce."""


import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch import nn

from beyond.rl.ppo import PPOConfig, ppo_update
from beyond.rl.rollout import RolloutStorage

N, T = 4, 8


class Evaluator(nn.Module):
    """forward = the evaluate callable, so that DDP hooks the backward of what it computes."""

    def __init__(self):
        super().__init__()
        self.pi, self.v = nn.Linear(3, 2), nn.Linear(3, 1)
        self.poison = False

    def forward(self, batch):
        x = batch["obs"]["x"]
        d = torch.distributions.Categorical(logits=self.pi(x))
        values = self.v(x).squeeze(1)
        return d.log_prob(batch["actions"]), d.entropy(), values * float("nan") if self.poison else values


def _worker(rank: int, init_file: str, results):
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=2)
    torch.set_num_threads(1)
    torch.manual_seed(0)  # the same initial parameters on both ranks (DDP also broadcasts them)
    model = Evaluator()
    ddp = nn.parallel.DistributedDataParallel(model)
    optimizer = torch.optim.Adam(ddp.parameters(), lr=1e-2)
    config = PPOConfig()
    g = torch.Generator().manual_seed(10 + rank)
    storage = RolloutStorage(T, N, {"x": ((3,), torch.float32)}, (0,))
    storage.reset({"x": torch.randn(N, 3, generator=g)})
    for _ in range(T // 4 if rank else T):  # rank 1 is pre-empted after a quarter of the rollout
        storage.insert(torch.randint(0, 2, (N,), generator=g), torch.full((N,), -0.7), torch.zeros(N),
                       torch.randn(N, generator=g), torch.zeros(N), {"x": torch.randn(N, 3, generator=g)})
    storage.compute_returns(torch.zeros(N), config)
    out = {}
    ppo_update(ddp, ddp.parameters(), optimizer, storage, config, 1e-2, torch.Generator().manual_seed(rank), 0)
    out["params"] = torch.cat([p.detach().flatten() for p in model.parameters()])
    model.poison = rank == 0
    before = out["params"].clone()
    try:
        ppo_update(ddp, ddp.parameters(), optimizer, storage, config, 1e-2, None, update_index=1)
        out["error"] = None
    except FloatingPointError as e:
        out["error"] = str(e)
    out["unchanged"] = torch.equal(before, torch.cat([p.detach().flatten() for p in model.parameters()]))
    results[rank] = out
    dist.destroy_process_group()


@pytest.mark.skipif(not dist.is_available(), reason="torch.distributed unavailable")
def test_ddp_ranks_stay_in_sync_and_fail_together(tmp_path):
    ctx = mp.get_context("spawn")
    results = ctx.Manager().dict()
    procs = [ctx.Process(target=_worker, args=(r, str(tmp_path / "init"), results)) for r in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=60)
    alive = [p for p in procs if p.is_alive()]
    for p in alive:
        p.kill()
    assert not alive, "a rank hung"
    assert all(p.exitcode == 0 for p in procs)
    r0, r1 = results[0], results[1]
    torch.testing.assert_close(r0["params"], r1["params"], rtol=0, atol=0)  # identical after the update
    assert "non-finite PPO loss at update 1" in r0["error"]  # the rank whose critic went NaN
    assert "non-finite PPO gradient norm at update 1" in r1["error"]  # its NaN reached rank 1's gradients
    assert r0["unchanged"] and r1["unchanged"]
