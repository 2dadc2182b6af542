"""The paper's global policy: an actor-critic that picks a goal point on the agent-centred map.

SPEC.md section 5: the input is the 25-channel map cropped to ``crop`` x ``crop`` cells around the
agent (not rotated, zeros off the map), the target category and the agent's orientation; the actor
is a 2-D Gaussian (mean from the network, a learned state-independent log standard deviation)
whose sample goes through a sigmoid into [0, 1]^2 (read as a cell or as (rho, phi) by the
cartesian or polar decoding; the weights of one decoding are never loaded as the other).

Input, ``INPUT_CHANNELS`` = 29 planes of the crop, each max-pooled by ``pool`` (4: 256 -> 64):

- 0..24: the paper's 25 map channels;
- 25 (derived): the map's ``explored`` plane (cells seen by depth, the floor included), kept by
  the map beside its 25 channels: without it the policy cannot tell seen free space from unseen space,
  both being 0 on every paper channel;
- 26 (derived): the target category's own channel (``category_channel(target)``) again, so the
  network need not learn 21 ways of finding it from the target embedding alone;
- 27 (derived): the frontier, computed on the pooled planes: seen cells (``explored``, or within
  ``beyond.mapping.frontier.SEEN_RADIUS`` of the trajectory, channel 23) that are not occupied
  (channel 22) and touch an unseen one. Where to explore
  is the policy's whole job until the target is mapped; with the frontier given, its convolutions
  need not rediscover the boundary of the seen space from two planes;
- 28 (derived): the path distance from the agent, in pooled cells (4-connected steps over the
  pooled cells not occupied, channel 22, unknown ones included as A* treats them; the agent's own
  3 x 3 cells always passable; capped at 254, ``UNREACHABLE`` = 255). The nearest frontier by
  straight line is often behind a wall; the frontier agent goes to the nearest by path, and so does
  the spatial head's prior with this plane. The network reads it divided by half the input side.

The network adds three fixed planes of its own (row, column and distance from the crop's centre,
CoordConv): a convolution is translation-invariant, and a goal must be placed relative to the
agent. They are constants, built in the network, not stored in rollouts.

The max-pool is the network's first, fixed operation; it runs in ``policy_input`` (numpy) rather
than in the network so that rollouts store the pooled uint8 planes (29 x 64 x 64 = 119 KB a step
instead of 1.6 MB for the raw crop). The pooled value is presence: 1 where any cell of the window
is nonzero (the map holds 0/1 only, so this is exactly the max).

Network (sized for a CPU): three 3x3 stride-2 convs (64 -> 32 -> 16 -> 8) on the 29 + 3 planes, a linear layer to
``features``; the target as an embedding and the compass as [cos, sin] (no wrap-around at +-pi);
a GRU core (or an MLP with the same interface, its hidden state always zeros); a linear actor mean
(orthogonal init, gain 0.01: goals start near the centre) and a linear critic.

Why PPO may use the Gaussian log-probability of the pre-sigmoid sample u: the action taken is
y = sigmoid(u), whose density is p(u) / |dy/du| with log |dy/du| = sum log(y (1 - y)). That term
depends on the action only, not on the parameters, so it cancels in the ratio new / old: the ratio
is the same in u and in y. The rollout therefore stores u and the update evaluates Gaussian
log-probabilities. The entropy bonus is the Gaussian's, sum(log_std) + const: the squashed
distribution's entropy has no closed form.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from beyond.mapping.frontier import SEEN_RADIUS, bfs_steps, dilate_square, frontier_cells
from beyond.mapping.semantic_map import NUM_CHANNELS, OCCUPIED, TRAJECTORY, category_channel
from beyond.policies.goal_decoding import DECODINGS
from beyond.policies.planner_net import gru_sequence
from beyond.sim.categories import NUM_CATEGORIES
EXPLORED_CHANNEL = NUM_CHANNELS  # 25
TARGET_CHANNEL = NUM_CHANNELS + 1  # 26
FRONTIER_CHANNEL = NUM_CHANNELS + 2  # 27
PATH_CHANNEL = NUM_CHANNELS + 3  # 28
UNREACHABLE = 255  # the path plane's value where no path leads
COORD_PLANES = 3  # the network's own row, column and radius planes
HEADS = ("linear", "spatial")
SPATIAL_EPS = 1e-3  # the spatial head's expected point is kept this far inside (0, 1) for its logit
SPATIAL_WINDOW = 2  # the spatial head's expectation is over the (2 w + 1)^2 input cells around its best cell
INPUT_CHANNELS = NUM_CHANNELS + 4  # 29
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


@dataclass(frozen=True)
class GlobalPolicyConfig:
    decoding: str = "cartesian"  # "cartesian" or "polar": stored so one is never loaded as the other
    crop: int = 256  # map crop side in cells; must equal MapConfig.crop of the map it is used with
    pool: int = 4  # fixed max-pool factor applied by policy_input (crop must be divisible by it)
    conv_widths: tuple[int, int, int] = (32, 64, 64)
    features: int = 256
    target_embedding: int = 32
    hidden_size: int = 256
    recurrent: bool = True  # GRU core; False: an MLP core (hidden state kept as zeros)
    # -1: a standard deviation of 0.37 in logit space, about 1 m around a cartesian goal near the
    # agent; 0 spreads the first samples over the whole crop
    init_log_std: float = -1.0
    # "linear": the mean from the core's output; "spatial": a place on the input planes (64 x 64),
    # chosen by logits over them: the 1x1-conv logits of the second conv's 16 x 16 feature map
    # (modulated by the core's output), each read by its 4 x 4 input cells, plus priors (below);
    # the point is the softmax expectation over the (2 SPATIAL_WINDOW + 1)^2 cells around the best
    # one (a local soft-argmax: two frontiers at one distance on either side would otherwise
    # average to the agent's own cell). For the polar decoding that point is read as (rho, phi)
    # from the agent (``polar_of_point``), rho = 1 at half the crop's side: the agent's ``max_rho``
    # must be that many metres.
    head: str = "linear"
    # The spatial head's logits are spatial_scale x (learned + frontier_prior x [a frontier cell]
    # - radius_prior x [its path distance from the agent, in half input sides]). The defaults start
    # the policy at "the nearest frontier by path", the frontier agent's rule (1.25 logits per
    # 0.2 m cell farther; a reachable frontier within 4 half sides above any other cell; an
    # unreachable one below the agent's surroundings); both priors are learned. The scale is a fixed
    # inverse temperature: with it, an Adam step moves the learned logits as much as the priors'
    # gaps (without it PPO left the prior untouched: weights moved by 0.02 in 700 steps).
    spatial_scale: float = 40.0
    frontier_prior: float = 4.0
    radius_prior: float = 1.0
    # A linear context term of the spatial head's logits on frontier cells, per target category:
    # the share of each k x k window (pooled cells, odd k, one entry per window) around a cell held
    # by each category, by unseen space, by obstacles and by frontier (``context_planes``), dotted
    # with the target's weights (zero at initialisation: the prior unchanged). Empty: none.
    context_windows: tuple[int, ...] = ()

    def __post_init__(self):
        if self.decoding not in DECODINGS:
            raise ValueError(f"GlobalPolicyConfig.decoding must be one of {DECODINGS}, got {self.decoding!r}")
        for name in ("crop", "pool", "features", "target_embedding", "hidden_size"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f"GlobalPolicyConfig.{name} must be an integer >= 1, got {v!r}")
        if self.crop % self.pool:
            raise ValueError(f"GlobalPolicyConfig.crop ({self.crop}) must be divisible by pool ({self.pool})")
        if len(self.conv_widths) != 3 or min(self.conv_widths) < 1:
            raise ValueError(f"conv_widths needs 3 positive entries, got {self.conv_widths}")
        if not isinstance(self.recurrent, bool):
            raise ValueError(f"GlobalPolicyConfig.recurrent must be a bool, got {self.recurrent!r}")
        if not math.isfinite(self.init_log_std):
            raise ValueError(f"GlobalPolicyConfig.init_log_std must be finite, got {self.init_log_std}")
        if not (isinstance(self.spatial_scale, (int, float)) and self.spatial_scale > 0):
            raise ValueError(f"GlobalPolicyConfig.spatial_scale must be > 0, got {self.spatial_scale!r}")
        for name in ("frontier_prior", "radius_prior"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"GlobalPolicyConfig.{name} must be a finite number, got {v!r}")
        if self.head not in HEADS:
            raise ValueError(f"GlobalPolicyConfig.head must be one of {HEADS}, got {self.head!r}")
        windows = tuple(self.context_windows)
        if any(isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1 or k % 2 == 0 for k in windows):
            raise ValueError(f"GlobalPolicyConfig.context_windows must be odd integers >= 1, got {self.context_windows!r}")
        if windows and self.head != "spatial":
            raise ValueError("GlobalPolicyConfig.context_windows needs head='spatial' (a term of its logits)")
        object.__setattr__(self, "context_windows", tuple(int(k) for k in windows))

    @property
    def input_side(self) -> int:
        """Side of the pooled input planes (crop // pool)."""
        return self.crop // self.pool

    # keys added after weights files were first written: a file without one means its default
    ADDED_KEYS = ("context_windows",)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["conv_widths"] = list(self.conv_widths)
        d["context_windows"] = list(self.context_windows)
        return d

    @staticmethod
    def from_dict(d: dict) -> "GlobalPolicyConfig":
        d = dict(d)
        d["conv_widths"] = tuple(d["conv_widths"])
        d["context_windows"] = tuple(d.get("context_windows", ()))
        return GlobalPolicyConfig(**d)


# ------------------------------------------------------------------------------------------
# input
# ------------------------------------------------------------------------------------------
def _pool_presence(planes: np.ndarray, p: int, out: np.ndarray) -> None:
    """``out`` (C, k/p, k/p) = 1 where any cell of the p x p window of ``planes`` (C, k, k) uint8
    is nonzero. ORs of p slices, no per-cell loop: numpy's ``max`` over two axes is ~200x slower."""
    c, k, _ = planes.shape
    m = k // p
    rows = planes.reshape(c, m, p, k)
    acc = rows[:, :, 0].copy()  # (c, m, k), contiguous
    for i in range(1, p):
        np.bitwise_or(acc, rows[:, :, i], out=acc)
    if p in (2, 4, 8):  # p adjacent bytes read as one integer: nonzero iff any byte is
        wide = acc.view({2: np.uint16, 4: np.uint32, 8: np.uint64}[p])
        np.not_equal(wide, 0, out=out)
        return
    cols = acc.reshape(c, m, m, p)
    red = cols[..., 0].copy()
    for j in range(1, p):
        np.bitwise_or(red, cols[..., j], out=red)
    np.not_equal(red, 0, out=out)


def frontier_plane(explored: np.ndarray, occupied: np.ndarray, trajectory: np.ndarray, seen_radius: int) -> np.ndarray:
    """Frontier cells of (h, w) 0/1 planes: seen (explored, or within ``seen_radius`` cells of the
    trajectory), not occupied, and 4-adjacent to an unseen cell. uint8 0/1."""
    seen = (explored > 0) | dilate_square(trajectory > 0, seen_radius)
    return frontier_cells(seen, occupied == 0).astype(np.uint8)


def path_plane(occupied: np.ndarray) -> np.ndarray:
    """uint8 (m, m): 4-connected steps from the centre cell (m // 2, m // 2), the agent's, over the
    cells of ``occupied`` (m, m) that are 0 (the centre's 3 x 3 always passable: the agent may
    stand next to a pooled obstacle cell); capped at UNREACHABLE - 1, UNREACHABLE where no path."""
    m = occupied.shape[0]
    passable = occupied == 0
    c = m // 2
    passable[max(c - 1, 0):c + 2, max(c - 1, 0):c + 2] = True
    steps = bfs_steps(passable, c, c)
    return np.where(steps < 0, UNREACHABLE, np.minimum(steps, UNREACHABLE - 1)).astype(np.uint8)


def policy_input(semantic_map, target: int, config: GlobalPolicyConfig, given_up=None) -> np.ndarray:
    """uint8 (INPUT_CHANNELS, crop // pool, crop // pool): the agent-centred crop of the map's 25
    channels and its ``explored`` plane, max-pooled by ``pool`` (0/1 presence), the pooled channel
    of ``target`` (a task id), the frontier of the pooled planes and the path distance over them.
    ``given_up``: an optional map-sized bool mask of cells the agent counts as explored besides
    (the surroundings of goals it could not reach: no frontier there). What rollouts store and the
    network takes as ``map``."""
    if semantic_map.config.crop != config.crop:
        raise ValueError(f"the map's crop is {semantic_map.config.crop} cells, the policy's config.crop is "
                         f"{config.crop}: they must be equal")
    m = config.input_side
    out = np.empty((INPUT_CHANNELS, m, m), dtype=np.uint8)
    _pool_presence(semantic_map.crop(), config.pool, out[:NUM_CHANNELS])
    seen = semantic_map.explored if given_up is None else semantic_map.explored | given_up
    explored = semantic_map.crop_array(seen[None])
    _pool_presence(explored, config.pool, out[EXPLORED_CHANNEL:TARGET_CHANNEL])
    out[TARGET_CHANNEL] = out[category_channel(target)]
    radius = int(round(SEEN_RADIUS / (semantic_map.config.resolution * config.pool)))
    out[FRONTIER_CHANNEL] = frontier_plane(out[EXPLORED_CHANNEL], out[OCCUPIED], out[TRAJECTORY], radius)
    out[PATH_CHANNEL] = path_plane(out[OCCUPIED])
    return out


CONTEXT_PLANES = NUM_CATEGORIES + 3  # per window: the categories, unseen space, obstacles, frontier


def context_planes(planes: torch.Tensor, windows: tuple[int, ...]) -> torch.Tensor:
    """(B, CONTEXT_PLANES * len(windows), side, side) from the policy's input planes as floats (B,
    >= FRONTIER_CHANNEL + 1, side, side): for each window side k (odd), the share of the k x k
    cells centred on each cell (those beyond the crop's edge counting as empty) that hold each
    category, that are unseen (not ``explored``), occupied, and on the frontier."""
    first = category_channel(0)
    base = torch.cat([planes[:, first:first + NUM_CATEGORIES], 1.0 - planes[:, EXPLORED_CHANNEL:EXPLORED_CHANNEL + 1],
                      planes[:, OCCUPIED:OCCUPIED + 1], planes[:, FRONTIER_CHANNEL:FRONTIER_CHANNEL + 1]], dim=1)
    pool = nn.functional.avg_pool2d  # a k x k mean (zero padded) is a k x 1 mean of 1 x k means: O(2k), not O(k^2)
    return torch.cat([pool(pool(base, (k, 1), 1, (k // 2, 0)), (1, k), 1, (0, k // 2)) for k in windows], dim=1)


def coordinate_planes(side: int) -> torch.Tensor:
    """(COORD_PLANES, side, side): row and column in [-1, 1] and the distance from the centre
    (1 at the middle of an edge)."""
    t = (torch.arange(side, dtype=torch.float32) + 0.5) / side * 2.0 - 1.0
    rows, cols = torch.meshgrid(t, t, indexing="ij")
    return torch.stack([rows, cols, torch.sqrt(rows * rows + cols * cols)])


# ------------------------------------------------------------------------------------------
# distributions (pure functions)
# ------------------------------------------------------------------------------------------
def gaussian_log_prob(u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Log-density of a diagonal Gaussian at ``u``, summed over the last dim."""
    z = (u - mean) * torch.exp(-log_std)
    return (-0.5 * z * z - log_std - _LOG_SQRT_2PI).sum(-1)


def sigmoid_gaussian_log_prob(y: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Log-density of y = sigmoid(u) in (0, 1)^d, u ~ N(mean, exp(log_std)^2), summed over the
    last dim: change of variables, log p(logit y) - sum log(y (1 - y))."""
    return gaussian_log_prob(torch.logit(y), mean, log_std) - (torch.log(y) + torch.log1p(-y)).sum(-1)


def polar_of_point(point: torch.Tensor, compass: torch.Tensor) -> torch.Tensor:
    """(B, 2) points (row, col) in [0, 1]^2 of the north-up crop centred on the agent, as the polar
    decoding's (rho / half the crop's side, (phi / pi + 1) / 2), phi in the agent's frame (Habitat's
    convention, positive = left) for an agent with ``compass`` (B,): ``episodic_polar`` in torch.
    rho is capped at 1 (the corners of the crop are farther than half its side)."""
    forward, right_ep = 1.0 - 2.0 * point[:, 0], 2.0 * point[:, 1] - 1.0  # episodic, half-sides
    c, s = torch.cos(compass), -torch.sin(compass)  # rotating by -compass: into the agent's frame
    ahead, right = forward * c + right_ep * s, right_ep * c - forward * s
    # A point on the agent itself (no frontier anywhere: the radius prior alone) has no direction:
    # the gradients of sqrt and atan2 are 0/0 there. Nudged 1e-6 ahead, both stay finite.
    ahead = ahead + (ahead * ahead + right * right < 1e-12).to(ahead.dtype) * 1e-6
    rho = torch.sqrt(ahead * ahead + right * right).clamp(max=1.0)
    phi = torch.atan2(-right, ahead)
    return torch.stack([rho, (phi / math.pi + 1.0) / 2.0], dim=1)


def local_soft_argmax(logits: torch.Tensor, window: int) -> torch.Tensor:
    """(B, 2) expected (row, col) in [0, 1]^2 of the cell centres of (B, h, w) ``logits``, under
    their softmax restricted to the (2 window + 1)^2 cells around each map's largest logit (cut at
    the edges). Differentiable in the logits of those cells; the choice of the window is not."""
    b, h, w = logits.shape
    best = logits.reshape(b, -1).argmax(1)
    r0, c0 = best // w, best % w
    offsets = torch.arange(-window, window + 1, device=logits.device)
    rows = r0[:, None] + offsets  # (B, k)
    cols = c0[:, None] + offsets
    valid = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]  # (B, k, k)
    rr, cc = rows.clamp(0, h - 1), cols.clamp(0, w - 1)
    patch = logits[torch.arange(b, device=logits.device)[:, None, None], rr[:, :, None], cc[:, None, :]]
    patch = patch.masked_fill(~valid, float("-inf"))
    prob = torch.softmax(patch.reshape(b, -1), dim=1).view_as(patch)
    y = (prob.sum(2) * (rr.to(prob.dtype) + 0.5)).sum(1) / h
    x = (prob.sum(1) * (cc.to(prob.dtype) + 0.5)).sum(1) / w
    return torch.stack([y, x], dim=1)


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    """Entropy of a diagonal Gaussian, summed over the last dim (independent of the mean)."""
    return (log_std + 0.5 + _LOG_SQRT_2PI).sum(-1)


# ------------------------------------------------------------------------------------------
# network
# ------------------------------------------------------------------------------------------
class GlobalPolicyNet(nn.Module):
    """``sample`` for rollouts and the agent, ``evaluate_actions`` for the PPO update.

    Observations are a dict of tensors: ``map`` uint8 (B, INPUT_CHANNELS, crop // pool,
    crop // pool) from ``policy_input``, ``objectgoal`` long (B,) task ids, ``compass`` float (B,)
    radians. ``hidden`` (B, hidden_size); ``masks`` (B,) float, 0 where an episode starts: the GRU
    state is zeroed there. Actions are the pre-sigmoid Gaussian samples u (B, 2); ``goal(u)`` is
    the point in [0, 1]^2."""

    def __init__(self, config: GlobalPolicyConfig = GlobalPolicyConfig()):
        super().__init__()
        self.config = c = config
        w1, w2, w3 = c.conv_widths
        self.cnn = nn.Sequential(
            nn.Conv2d(INPUT_CHANNELS + COORD_PLANES, w1, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(w1, w2, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(w2, w3, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Flatten(),
        )
        # constants, not parameters: persistent=False keeps them out of the weights file
        self.register_buffer("coords", coordinate_planes(c.input_side), persistent=False)
        with torch.no_grad():
            flat = self.cnn(torch.zeros(1, INPUT_CHANNELS + COORD_PLANES, c.input_side, c.input_side)).shape[1]
        self.visual = nn.Sequential(nn.Linear(flat, c.features), nn.ReLU(inplace=True))
        self.target = nn.Embedding(NUM_CATEGORIES, c.target_embedding)
        core_in = c.features + c.target_embedding + 2  # + [cos, sin] of the compass
        if c.recurrent:
            self.gru = nn.GRU(core_in, c.hidden_size)
        else:
            self.mlp = nn.Sequential(nn.Linear(core_in, c.hidden_size), nn.ReLU(inplace=True))
        if c.head == "linear":
            self.actor = nn.Linear(c.hidden_size, 2)
            nn.init.orthogonal_(self.actor.weight, gain=0.01)
            nn.init.zeros_(self.actor.bias)
        else:
            self.spatial_film = nn.Linear(c.hidden_size, w2)
            self.spatial_logits = nn.Conv2d(w2 + COORD_PLANES, 1, 1)
            self.register_buffer("spatial_coords", coordinate_planes(c.input_side // 4), persistent=False)
            self.frontier_prior = nn.Parameter(torch.tensor(float(c.frontier_prior)))
            self.radius_prior = nn.Parameter(torch.tensor(float(c.radius_prior)))
            nn.init.zeros_(self.spatial_logits.weight)  # a uniform softmax: goals start at the centre
            nn.init.zeros_(self.spatial_logits.bias)
            if c.context_windows:
                self.context_weight = nn.Parameter(torch.zeros(NUM_CATEGORIES, CONTEXT_PLANES * len(c.context_windows)))
        self.critic = nn.Linear(c.hidden_size, 1)
        self.log_std = nn.Parameter(torch.full((2,), float(c.init_log_std)))
        nn.init.orthogonal_(self.critic.weight)
        nn.init.zeros_(self.critic.bias)

    def initial_hidden(self, batch: int, device=None) -> torch.Tensor:
        return torch.zeros(batch, self.config.hidden_size, device=device)

    @staticmethod
    def goal(action: torch.Tensor) -> torch.Tensor:
        """The goal point in [0, 1]^2 of pre-sigmoid actions u (..., 2)."""
        return torch.sigmoid(action)

    def _features(self, obs: dict) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None]:
        """(the core's input [B, F], for the spatial head (its feature map after the second conv,
        the frontier plane pooled to that size), else None)."""
        x = obs["map"]
        side = self.config.input_side
        if x.dim() != 4 or tuple(x.shape[1:]) != (INPUT_CHANNELS, side, side):
            raise ValueError(f"obs['map'] must be (B, {INPUT_CHANNELS}, {side}, {side}) for crop {self.config.crop} "
                             f"/ pool {self.config.pool}, got {tuple(x.shape)}")
        compass = obs["compass"].reshape(-1).float()
        planes = x.float()
        path = planes[:, PATH_CHANNEL:PATH_CHANNEL + 1] / (side / 2)  # in half sides, as the coordinates
        planes = torch.cat([planes[:, :PATH_CHANNEL], path, self.coords.expand(x.shape[0], -1, -1, -1)], dim=1)
        mid = self.cnn[:4](planes)  # after the second conv: (B, w2, side / 4, side / 4)
        feats = torch.cat([self.visual(self.cnn[4:](mid)), self.target(obs["objectgoal"].reshape(-1).long()),
                           torch.cos(compass)[:, None], torch.sin(compass)[:, None]], dim=1)
        if self.config.head != "spatial":
            return feats, None
        context = None
        if self.config.context_windows:
            weights = self.context_weight[obs["objectgoal"].reshape(-1).long()]  # (B, K)
            context = torch.einsum("bkhw,bk->bhw", context_planes(planes, self.config.context_windows), weights)
        return feats, (mid, planes[:, FRONTIER_CHANNEL], path[:, 0], context)

    def spatial_logits_map(self, out: torch.Tensor, spatial) -> torch.Tensor:
        """The spatial head's logits (B, side, side) over the input cells, from the core's output
        and (the 16 x 16 feature map, the frontier plane, the path plane in half sides, the context
        term or None)."""
        mid, frontier, path, context = spatial
        h = torch.relu(mid + self.spatial_film(out)[:, :, None, None])
        learned = self.spatial_logits(torch.cat([h, self.spatial_coords.expand(h.shape[0], -1, -1, -1)], dim=1))
        k = frontier.shape[-1] // learned.shape[-1]
        learned = learned[:, 0].repeat_interleave(k, dim=1).repeat_interleave(k, dim=2)
        inner = learned + self.frontier_prior * frontier - self.radius_prior * path
        # the context weighs frontier cells against each other only: it never makes a goal of a seen cell
        return self.config.spatial_scale * (inner if context is None else inner + context * frontier)

    def _mean(self, out: torch.Tensor, spatial, compass: torch.Tensor) -> torch.Tensor:
        """The actor's mean (pre-sigmoid) from the core's output (and, for the spatial head, its
        planes; the compass turns its point into the polar decoding's output)."""
        if spatial is None:
            return self.actor(out)
        logits = self.spatial_logits_map(out, spatial)
        point = local_soft_argmax(logits, SPATIAL_WINDOW)
        if self.config.decoding == "polar":
            point = polar_of_point(point, compass.reshape(-1).float())
        point = point.clamp(SPATIAL_EPS, 1.0 - SPATIAL_EPS)
        return torch.log(point) - torch.log1p(-point)

    def _recur(self, features: torch.Tensor, hidden: torch.Tensor, masks: torch.Tensor):
        """The core over a (T, n) sequence of features [T*n, F] from hidden [n, H]; the state is
        zeroed before step t wherever masks[t] is 0. Returns outputs [T*n, H], final hidden [n, H]."""
        if not self.config.recurrent:
            return self.mlp(features), torch.zeros_like(hidden)
        return gru_sequence(self.gru, features, hidden, masks)

    def forward(self, obs: dict, hidden: torch.Tensor, masks: torch.Tensor):
        """One step: (actor mean [B, 2], value [B], new hidden [B, H])."""
        feats, spatial = self._features(obs)
        out, h = self._recur(feats, hidden, masks.reshape(1, -1))
        return self._mean(out, spatial, obs["compass"]), self.critic(out).squeeze(1), h

    @torch.no_grad()
    def sample(self, obs: dict, hidden: torch.Tensor, masks: torch.Tensor,
               generator: torch.Generator | None = None, deterministic: bool = False):
        """(action u [B, 2] pre-sigmoid, Gaussian log-probability of u [B], value [B], new hidden
        [B, H]); deterministic: u = the mean."""
        return self.sample_with_mean(obs, hidden, masks, generator, deterministic)[:4]

    @torch.no_grad()
    def sample_with_mean(self, obs: dict, hidden: torch.Tensor, masks: torch.Tensor,
                         generator: torch.Generator | None = None, deterministic: bool = False):
        """``sample``'s four values and the Gaussian's mean [B, 2] (pre-sigmoid), for an agent
        that shows what it decided (its standard deviation is ``exp(log_std)``)."""
        mean, value, h = self(obs, hidden, masks)
        for name, t in (("actor mean", mean), ("value", value), ("log_std", self.log_std)):
            if not torch.isfinite(t).all():
                raise FloatingPointError(f"global policy: non-finite {name} (NaN/inf weights or input)")
        if deterministic:
            u = mean
        else:
            noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
            u = mean + torch.exp(self.log_std) * noise
        return u, gaussian_log_prob(u, mean, self.log_std), value, h, mean

    def evaluate_actions(self, obs: dict, hidden: torch.Tensor, masks: torch.Tensor, actions: torch.Tensor):
        """For PPO: observations of a (T, n) sequence flattened to [T*n, ...], the hidden state
        [n, H] before its first step, masks [T, n], pre-sigmoid actions [T*n, 2]. Returns
        (log-probabilities [T*n], entropies [T*n], values [T*n])."""
        feats, spatial = self._features(obs)
        out, _ = self._recur(feats, hidden, masks)
        mean = self._mean(out, spatial, obs["compass"])
        logp = gaussian_log_prob(actions.reshape(mean.shape), mean, self.log_std)
        return logp, gaussian_entropy(self.log_std).expand(mean.shape[0]), self.critic(out).squeeze(1)
