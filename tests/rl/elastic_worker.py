"""One rank of a 2-rank run under torchrun, for the fault-tolerance test (test_elastic.py).

``python -m torch.distributed.run --standalone --nproc-per-node 2 --max-restarts 1 elastic_worker.py
OUT KILL_AT``: trains a tiny policy on deterministic fake envs with a checkpoint every update. With
KILL_AT > 0, rank 1 dies (exit code 1, no clean-up) at its KILL_AT-th env step of the first attempt;
torchrun's agent then restarts both ranks, which resume from the last checkpoint."""

import os
import sys

import numpy as np
import torch

from beyond.rl.ppo import PPOConfig
from beyond.rl.trainer import TrainTask, train


class Net(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.pi, self.v = torch.nn.Linear(1, 3), torch.nn.Linear(1, 1)

    def forward(self, obs, hidden, masks):
        x = obs["x"].float().view(-1, 1)
        return self.pi(x), self.v(x).squeeze(1), hidden

    def sample(self, obs, hidden, masks, generator=None):
        logits, v, h = self(obs, hidden, masks)
        a = torch.multinomial(torch.softmax(logits, 1), 1, generator=generator)[:, 0]
        return a, torch.log_softmax(logits, 1).gather(1, a[:, None])[:, 0], v, h

    def evaluate_actions(self, obs, hidden, masks, actions):
        x = obs["x"].float().view(-1, 1)
        d = torch.distributions.Categorical(logits=self.pi(x))
        return d.log_prob(actions.long()), d.entropy(), self.v(x).squeeze(1)


class CountingEnvs:
    """Two envs on a counter: observation = steps since the episode began (mod 5), reward = the
    action taken times the observation; an episode ends every 4 steps."""

    num_envs = 2

    def __init__(self, rank: int, kill_at: int, out: str):
        self.rank, self.kill_at, self.out = rank, kill_at, out
        self.t, self.calls = np.zeros(2, dtype=np.int64), 0

    def reset(self, seed=None):
        self.t[:] = 0
        return {"x": self.t.copy()}, {}

    def step(self, actions):
        self.calls += 1
        first_attempt = os.environ.get("TORCHELASTIC_RESTART_COUNT", "0") == "0"
        if self.kill_at and self.rank == 1 and first_attempt and self.calls == self.kill_at:
            with open(os.path.join(self.out, "rank1_crashed"), "w") as f:  # the test's proof that it died
                f.write(str(self.calls))
            os._exit(1)  # a crash: no checkpoint, no clean-up
        rewards = np.asarray(actions, dtype=np.float64) * (self.t % 5)
        self.t += 1
        done = self.t % 4 == 0
        info = {"_episode": done, "episode": {"success": done * 1.0, "spl": done * 0.5, "r": done * 1.0}}
        return {"x": self.t % 5}, rewards, done, np.zeros(2, dtype=bool), info

    def get_state(self):
        return {"t": self.t.tolist()}  # plain values: checkpoints load weights_only

    def set_state(self, state):
        self.t = np.array(state["t"], dtype=np.int64)
        return {"x": self.t % 5}

    def close(self):
        pass


def main(out: str, kill_at: int) -> None:
    rank = int(os.environ["RANK"])
    task = TrainTask(name="elastic", config_dict={"test": 1}, make_model=Net,
                     make_envs=lambda r, w: CountingEnvs(r, kill_at, out),
                     policy_obs=lambda o, prev: {"x": torch.as_tensor(o["x"])}, obs_spec={"x": ((), torch.long)},
                     hidden_size=1, evaluate=lambda m: {"success": 0.0, "spl": 0.0, "softspl": 0.0},
                     save_weights=lambda m, p, c: torch.save(m.state_dict(), p))
    config = type("Config", (), dict(total_frames=96, num_envs=2, rollout_steps=4, sync_frac=1.0, bc_frames=0,
                                      bc_lr=1e-3, ppo=PPOConfig(minibatches=1, lr=1e-2), eval_every=100,
                                      checkpoint_every=1, seed=3))()
    result = train(task, config, out, progress=False)
    attempt = os.environ.get("TORCHELASTIC_RESTART_COUNT", "0")
    print(f"rank {rank} attempt {attempt}: frames {result['frames']} update {result['update']}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
