import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from torch.distributions import Normal, SigmoidTransform, TransformedDistribution

from beyond.mapping.semantic_map import OCCUPIED, MapConfig, SemanticMap, category_channel
from beyond.policies.global_policy import (
    EXPLORED_CHANNEL, FRONTIER_CHANNEL, INPUT_CHANNELS, PATH_CHANNEL, TARGET_CHANNEL, UNREACHABLE, GlobalPolicyConfig, GlobalPolicyNet,
    coordinate_planes, frontier_plane, gaussian_entropy, gaussian_log_prob, policy_input, sigmoid_gaussian_log_prob,
)
from beyond.policies.global_policy_weights import (
    GLOBAL_POLICY_FORMAT, load_global_policy, save_global_policy,
)
from beyond.policies.planner_net import PlannerNet, PlannerNetConfig
from beyond.policies.planner_weights import save_planner

SMALL = GlobalPolicyConfig(crop=32, pool=4, conv_widths=(8, 8, 8), features=16, target_embedding=4, hidden_size=16)
SMALL_MAP = MapConfig(size=64, crop=32, edge_margin=16)


def _obs(b, config=SMALL, seed=0):
    g = torch.Generator().manual_seed(seed)
    side = config.input_side
    return {"map": (torch.rand(b, INPUT_CHANNELS, side, side, generator=g) < 0.3).to(torch.uint8),
            "objectgoal": torch.randint(0, 21, (b,), generator=g),
            "compass": (torch.rand(b, generator=g) * 2 - 1) * math.pi}


# ---- distributions -------------------------------------------------------------------------
def test_gaussian_log_prob_and_entropy_by_hand():
    lp = gaussian_log_prob(torch.tensor([1.0, 0.0]), torch.zeros(2), torch.tensor([0.0, math.log(2.0)]))
    assert lp.item() == pytest.approx(-0.5 - math.log(2.0) - math.log(2 * math.pi), abs=1e-6)
    log_std = torch.tensor([-0.3, 0.7])
    ref = Normal(torch.zeros(2), log_std.exp()).entropy().sum()
    assert gaussian_entropy(log_std).item() == pytest.approx(ref.item(), abs=1e-6)


def test_sigmoid_gaussian_density_integrates_to_one_and_matches_torch():
    mean, log_std = torch.tensor([0.3, -0.5], dtype=torch.float64), torch.tensor([-0.2, 0.1], dtype=torch.float64)
    n = 400
    c = (torch.arange(n, dtype=torch.float64) + 0.5) / n  # midpoint rule on [0, 1]^2
    y = torch.stack(torch.meshgrid(c, c, indexing="ij"), dim=-1).reshape(-1, 2)
    density = sigmoid_gaussian_log_prob(y, mean, log_std).exp()
    assert density.sum().item() / n**2 == pytest.approx(1.0, abs=2e-3)
    ref = TransformedDistribution(Normal(mean, log_std.exp()), [SigmoidTransform()]).log_prob(y).sum(-1)
    torch.testing.assert_close(sigmoid_gaussian_log_prob(y, mean, log_std), ref, atol=1e-8, rtol=1e-8)


def test_ppo_ratio_is_the_same_in_u_and_in_y():
    g = torch.Generator().manual_seed(3)
    u = torch.randn(50, 2, generator=g) * 2
    y = torch.sigmoid(u).double()
    old = (torch.randn(50, 2, generator=g), torch.tensor([0.2, -0.4]))
    new = (old[0] + 0.3 * torch.randn(50, 2, generator=g), torch.tensor([0.1, -0.2]))
    ratio_u = gaussian_log_prob(u, *new) - gaussian_log_prob(u, *old)
    new64, old64 = [t.double() for t in new], [t.double() for t in old]
    ratio_y = sigmoid_gaussian_log_prob(y, *new64) - sigmoid_gaussian_log_prob(y, *old64)
    assert ratio_u.abs().max() > 0.1  # the parameters really changed
    torch.testing.assert_close(ratio_u.double(), ratio_y, atol=1e-4, rtol=1e-4)


# ---- network ---------------------------------------------------------------------------------
def test_evaluate_actions_replays_the_step_by_step_rollout_and_trains_everything():
    torch.manual_seed(0)
    net = GlobalPolicyNet(SMALL)
    T, n = 3, 2
    obs = [_obs(n, seed=t) for t in range(T)]
    masks = torch.ones(T, n)
    masks[1, 0] = 0.0  # env 0 starts a new episode at step 1
    h0 = torch.randn(n, SMALL.hidden_size)
    h, logps, values, actions = h0, [], [], []
    g = torch.Generator().manual_seed(5)
    for t in range(T):
        mean, v, _ = net(obs[t], h, masks[t])
        a, lp, v2, h = net.sample(obs[t], h, masks[t], generator=g)
        torch.testing.assert_close(v, v2)
        assert torch.allclose(lp, gaussian_log_prob(a, mean, net.log_std))
        logps.append(lp)
        values.append(v)
        actions.append(a)
    flat = {k: torch.cat([o[k] for o in obs]) for k in obs[0]}
    lp, ent, val = net.evaluate_actions(flat, h0, masks, torch.cat(actions))
    assert lp.shape == ent.shape == val.shape == (T * n,)
    torch.testing.assert_close(lp, torch.cat(logps).detach(), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(val, torch.cat(values).detach(), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(ent, gaussian_entropy(net.log_std).expand(T * n))
    # without the mask the replay differs: the reset is really applied
    _, _, val2 = net.evaluate_actions(flat, h0, torch.ones(T, n), torch.cat(actions))
    assert not torch.allclose(val2[n:n + 1], val[n:n + 1], atol=1e-6)
    (-lp.mean() - 0.01 * ent.mean() + val.pow(2).mean()).backward()
    for name in ("log_std", "cnn.0.weight", "target.weight", "gru.weight_hh_l0", "actor.weight", "critic.weight"):
        grad = dict(net.named_parameters())[name].grad
        assert grad is not None and grad.abs().sum() > 0, name


def test_mlp_core_keeps_the_interface_with_a_zero_hidden_state():
    torch.manual_seed(0)
    net = GlobalPolicyNet(replace(SMALL, recurrent=False))
    obs, h = _obs(2), net.initial_hidden(2)
    mean, value, h1 = net(obs, h, torch.ones(2))
    assert mean.shape == (2, 2) and value.shape == (2,) and h1.shape == h.shape and not h1.any()
    flat = {k: torch.cat([v, v]) for k, v in obs.items()}
    _, _, val = net.evaluate_actions(flat, h, torch.ones(2, 2), torch.zeros(4, 2))
    torch.testing.assert_close(val, torch.cat([value, value]).detach())


def test_sampling_is_seeded_and_deterministic_sampling_gives_the_mean():
    torch.manual_seed(0)
    net = GlobalPolicyNet(SMALL).eval()
    obs, h, m = _obs(4), net.initial_hidden(4), torch.ones(4)
    a1 = net.sample(obs, h, m, generator=torch.Generator().manual_seed(7))[0]
    a2 = net.sample(obs, h, m, generator=torch.Generator().manual_seed(7))[0]
    a3 = net.sample(obs, h, m, generator=torch.Generator().manual_seed(8))[0]
    assert torch.equal(a1, a2) and not torch.equal(a1, a3)
    mean = net(obs, h, m)[0]
    a, lp, _, _ = net.sample(obs, h, m, deterministic=True)
    assert torch.equal(a, mean)
    # at the mean only the normalisation is left: -sum(log_std) - log(2 pi)
    expected = -float(net.log_std.detach().sum()) - math.log(2 * math.pi)
    torch.testing.assert_close(lp, torch.full((4,), expected))
    goal = net.goal(a)
    assert ((goal > 0) & (goal < 1)).all() and goal.shape == (4, 2)
    with torch.no_grad():
        net.actor.weight[0, 0] = float("nan")
    with pytest.raises(FloatingPointError, match="non-finite"):
        net.sample(obs, h, m)


def test_config_validation_and_input_shape_check():
    with pytest.raises(ValueError, match="decoding"):
        GlobalPolicyConfig(decoding="spherical")
    with pytest.raises(ValueError, match="divisible"):
        GlobalPolicyConfig(crop=30, pool=4)
    assert GlobalPolicyConfig.from_dict(SMALL.to_dict()) == SMALL
    net = GlobalPolicyNet(SMALL)
    bad = dict(_obs(1), map=torch.zeros(1, INPUT_CHANNELS, 16, 16, dtype=torch.uint8))
    with pytest.raises(ValueError, match="obs\\['map'\\]"):
        net(bad, net.initial_hidden(1), torch.ones(1))


# ---- input -----------------------------------------------------------------------------------
def test_policy_input_pools_the_crop_adds_explored_and_the_target_plane():
    smap = SemanticMap(SMALL_MAP)  # agent at cell (32, 32): the crop is rows / cols 16..47
    smap.grid[OCCUPIED, 16, 16] = 1  # crop (0, 0) -> pooled (0, 0)
    smap.grid[OCCUPIED, 19, 23] = 1  # crop (3, 7) -> pooled (0, 1)
    smap.grid[OCCUPIED, 15, 16] = 1  # outside the crop
    smap.grid[category_channel(5), 40, 33] = 1  # crop (24, 17) -> pooled (6, 4)
    smap.explored[44:48, 20:24] = 1  # crop rows 28..31, cols 4..7 -> pooled (7, 1)
    x = policy_input(smap, 5, SMALL)
    assert x.dtype == np.uint8 and x.shape == (INPUT_CHANNELS, 8, 8)
    assert set(zip(*np.nonzero(x[OCCUPIED]))) == {(0, 0), (0, 1)}
    assert set(zip(*np.nonzero(x[EXPLORED_CHANNEL]))) == {(7, 1)}
    assert set(zip(*np.nonzero(x[TARGET_CHANNEL]))) == {(6, 4)}
    np.testing.assert_array_equal(x[TARGET_CHANNEL], x[category_channel(5)])
    # the lone explored window is free and touches unseen cells: the only frontier cell
    assert set(zip(*np.nonzero(x[FRONTIER_CHANNEL]))) == {(7, 1)}
    assert x[:PATH_CHANNEL].sum() == 2 + 1 + 2 + 1 and x[:PATH_CHANNEL].max() == 1  # nothing else, values 0/1
    # the path plane: steps from the agent's pooled cell (4, 4) round the two occupied cells
    assert x[PATH_CHANNEL, 4, 4] == 0 and x[PATH_CHANNEL, 0, 4] == 4 and x[PATH_CHANNEL, 7, 0] == 7
    assert x[PATH_CHANNEL, 0, 2] == 6 and x[PATH_CHANNEL, 0, 0] == UNREACHABLE and x[PATH_CHANNEL, 0, 1] == UNREACHABLE
    assert not policy_input(smap, 6, SMALL)[TARGET_CHANNEL].any()  # another target: its own (empty) channel
    # a window of several marked cells (nonzero values) still pools to 1
    smap.grid[0, 16:20, 16:20] = 3
    assert policy_input(smap, 5, SMALL)[0, 0, 0] == 1
    with pytest.raises(ValueError, match="crop"):
        policy_input(smap, 5, GlobalPolicyConfig(crop=64))


def test_frontier_plane_is_seen_free_space_next_to_unseen():
    explored = np.zeros((9, 9), np.uint8)
    explored[2:7, 2:7] = 1
    occupied = np.zeros_like(explored)
    occupied[2, 2:7] = 1  # the top edge is a wall
    trajectory = np.zeros_like(explored)
    f = frontier_plane(explored, occupied, trajectory, seen_radius=0)
    ring = {(r, c) for r in range(3, 7) for c in range(2, 7) if r == 6 or c in (2, 6)}
    assert set(zip(*np.nonzero(f))) == ring  # the sides and bottom; not the wall, not the inside
    # cells near the trajectory count as seen even if depth never saw them
    trajectory[6, 4] = 1
    g = frontier_plane(explored, occupied, trajectory, seen_radius=1)
    assert g[7, 3:6].all() and not g[6, 3:6].any()  # the seen border moved down one row there
    assert not frontier_plane(np.ones_like(explored), occupied, trajectory, 0).any()  # nothing unseen


def test_coordinate_planes_are_centred():
    c = coordinate_planes(4)
    assert c.shape == (3, 4, 4)
    torch.testing.assert_close(c[0, :, 0], torch.tensor([-0.75, -0.25, 0.25, 0.75]))
    torch.testing.assert_close(c[1, 0], torch.tensor([-0.75, -0.25, 0.25, 0.75]))
    torch.testing.assert_close(c[2], torch.sqrt(c[0] ** 2 + c[1] ** 2))
    assert "coords" not in GlobalPolicyNet(SMALL).state_dict()  # constants, not weights


def test_policy_input_zero_pads_off_the_map_and_matches_a_reference_pool():
    smap = SemanticMap(SMALL_MAP)
    smap.grid[...] = 1
    smap.explored[...] = 1
    smap.pose = (28 * SMALL_MAP.resolution, 0.0, 0.0)  # agent at row 4: crop rows 0..11 are off the map
    assert smap.agent_cell() == (4, 32)
    x = policy_input(smap, 0, SMALL)
    assert not x[:FRONTIER_CHANNEL, :3].any() and x[:FRONTIER_CHANNEL, 3:].all()
    assert not x[FRONTIER_CHANNEL].any()  # every seen cell is occupied: no frontier
    rng = np.random.default_rng(1)
    smap.grid[...] = rng.random(smap.grid.shape) < 0.05
    for pool in (2, 4, 8, 16, 1):  # the packed-integer path (2, 4, 8) and the generic one
        cfg = GlobalPolicyConfig(crop=32, pool=pool)
        crop = smap.crop()
        ref = crop.reshape(25, 32 // pool, pool, 32 // pool, pool).max(axis=(2, 4))
        np.testing.assert_array_equal(policy_input(smap, 0, cfg)[:25], ref)


# ---- weights ---------------------------------------------------------------------------------
def test_weights_round_trip_and_strict_loading(tmp_path):
    torch.manual_seed(1)
    net = GlobalPolicyNet(SMALL).eval()
    with torch.no_grad():
        net.log_std.fill_(-0.5)
    save_global_policy(net, tmp_path / "g.pt", card={"spl": 0.1})
    loaded, card = load_global_policy(tmp_path / "g.pt", decoding="cartesian", crop=32)
    assert card == {"spl": 0.1} and loaded.config == SMALL and not loaded.training
    o, h, m = _obs(2), net.initial_hidden(2), torch.ones(2)
    for a, b in zip(net(o, h, m), loaded(o, h, m)):
        torch.testing.assert_close(a, b, atol=2e-2, rtol=0)  # float16 weights
    torch.testing.assert_close(loaded.log_std, net.log_std)
    obj = torch.load(tmp_path / "g.pt", weights_only=True)
    assert obj["format"] == GLOBAL_POLICY_FORMAT

    with pytest.raises(ValueError, match="'cartesian' decoding.*'polar'"):
        load_global_policy(tmp_path / "g.pt", decoding="polar")
    with pytest.raises(ValueError, match="32-cell crop, expected crop 256"):
        load_global_policy(tmp_path / "g.pt", crop=256)
    save_planner(PlannerNet(PlannerNetConfig(conv_widths=(4, 4, 4), visual_features=4, goal_features=4,
                                             action_embedding=4, hidden_size=4)), tmp_path / "planner.pt")
    with pytest.raises(ValueError, match="format 'beyond-planner-weights-v1'"):
        load_global_policy(tmp_path / "planner.pt")

    def broken(name, **changes):
        torch.save(dict(obj, **changes), tmp_path / name)
        return tmp_path / name

    with pytest.raises(ValueError, match="config has keys.*another architecture"):
        load_global_policy(broken("keys.pt", model_config={**obj["model_config"], "dropout": 0.1}))
    sd = dict(obj["state_dict"])
    sd["actor.w"] = sd.pop("actor.weight")
    with pytest.raises(ValueError, match="missing \\['actor.weight'\\], unexpected \\['actor.w'\\]"):
        load_global_policy(broken("renamed.pt", state_dict=sd))
    with pytest.raises(ValueError, match="critic.weight has shape"):
        load_global_policy(broken("shape.pt", state_dict={**obj["state_dict"], "critic.weight": torch.zeros(1, 3)}))


def test_missing_shipped_weights_say_how_to_train_them(monkeypatch, tmp_path):
    import beyond.policies.global_policy_weights as w

    path = (tmp_path / "beyond_policy_polar.pt").resolve()
    monkeypatch.setitem(w.SHIPPED_POLICY, "polar", path)
    with pytest.raises(FileNotFoundError, match="beyond train-policy --decoding polar") as e:
        load_global_policy(None, decoding="polar")
    assert str(path) in str(e.value)


def test_local_soft_argmax_is_the_expectation_around_the_best_cell():
    from beyond.policies.global_policy import local_soft_argmax

    logits = torch.full((2, 8, 8), -50.0)
    logits[0, 2, 5] = 10.0  # one hot cell
    logits[1, 0, 0], logits[1, 0, 1] = 10.0, 10.0  # two equal cells at the corner: their midpoint
    logits[1, 7, 7] = 9.9  # far away, nearly as large: outside the window, ignored
    y = local_soft_argmax(logits, 2)
    torch.testing.assert_close(y[0], torch.tensor([2.5 / 8, 5.5 / 8]))
    torch.testing.assert_close(y[1], torch.tensor([0.5 / 8, 1.0 / 8]))
    # differentiable in the window's logits
    logits = torch.zeros(1, 8, 8, requires_grad=True)
    with torch.no_grad():
        logits[0, 4, 4] = 1.0
    local_soft_argmax(logits, 1)[0, 1].backward()
    assert logits.grad[0, 4, 5] > 0 and logits.grad[0, 4, 3] < 0 and logits.grad[0, 0, 0] == 0


def test_spatial_head_points_at_the_cell_its_logits_favour():
    torch.manual_seed(0)
    net = GlobalPolicyNet(GlobalPolicyConfig(head="spatial")).eval()
    side = net.config.input_side
    with torch.no_grad():  # learned logits = 100 x feature channel 0: the hot 16 x 16 cell wins
        net.spatial_film.weight.zero_()
        net.spatial_film.bias.zero_()
        net.spatial_logits.weight.zero_()
        net.spatial_logits.weight[0, 0] = 100.0
        net.frontier_prior.zero_()
        net.radius_prior.zero_()
        mid = torch.zeros(1, net.config.conv_widths[1], side // 4, side // 4)
        mid[0, 0, 3, 12] = 1.0
        planes = (mid, torch.zeros(1, side, side), torch.zeros(1, side, side), None)
        y = torch.sigmoid(net._mean(torch.zeros(1, net.config.hidden_size), planes, torch.zeros(1)))[0]
    # its 4 x 4 input cells tie: the window's expectation is inside that block (rows 12-15, cols 48-51)
    assert 12 / side <= y[0] <= 16 / side and 48 / side <= y[1] <= 52 / side
    # PPO reaches every part of it
    net = GlobalPolicyNet(GlobalPolicyConfig(head="spatial"))
    with torch.no_grad():
        net.spatial_logits.weight.normal_()
    gen = torch.Generator().manual_seed(1)
    seq = {"map": (torch.rand(2, INPUT_CHANNELS, side, side, generator=gen) < 0.2).to(torch.uint8),
           "objectgoal": torch.tensor([2, 2]), "compass": torch.zeros(2)}
    logp, ent, val = net.evaluate_actions(seq, net.initial_hidden(1), torch.ones(2, 1), torch.zeros(2, 2))
    (logp.sum() + val.sum()).backward()
    assert net.spatial_film.weight.grad is not None and net.cnn[0].weight.grad.abs().sum() > 0
    assert net.frontier_prior.grad is not None and net.radius_prior.grad is not None


def _path_obs(occupied: np.ndarray, frontier: np.ndarray) -> dict:
    from beyond.policies.global_policy import path_plane

    x = np.zeros((INPUT_CHANNELS,) + occupied.shape, np.uint8)
    x[OCCUPIED], x[FRONTIER_CHANNEL], x[PATH_CHANNEL] = occupied, frontier, path_plane(occupied)
    return {"map": torch.from_numpy(x)[None], "objectgoal": torch.tensor([2]), "compass": torch.zeros(1)}


def test_spatial_head_starts_at_the_nearest_frontier_by_path():
    net = GlobalPolicyNet(GlobalPolicyConfig(head="spatial")).eval()
    side = net.config.input_side  # 64, the agent at (32, 32)
    occupied = np.zeros((side, side), np.uint8)
    frontier = np.zeros_like(occupied)
    frontier[26, 32] = 1  # 6 cells ahead by straight line, but behind a wall ...
    occupied[28, 20:45] = 1  # ... 25 cells wide: round it, 6 + 2 x 13 steps
    frontier[32, 47] = 1  # 15 cells to the right, in the open: the nearer by path
    obs = _path_obs(occupied, frontier)
    y = torch.sigmoid(net(obs, net.initial_hidden(1), torch.zeros(1))[0])[0]
    torch.testing.assert_close(y, torch.tensor([32.5 / side, 47.5 / side]), atol=0.02, rtol=0)
    # without the wall, the nearer by straight line is the nearer by path too
    obs = _path_obs(np.zeros_like(occupied), frontier)
    y = torch.sigmoid(net(obs, net.initial_hidden(1), torch.zeros(1))[0])[0]
    torch.testing.assert_close(y, torch.tensor([26.5 / side, 32.5 / side]), atol=0.02, rtol=0)
    # a frontier no path leads to is not a goal: no reachable frontier, the agent's own cell
    walled = np.zeros_like(occupied)
    walled[20, :] = 1
    only_behind = np.zeros_like(frontier)
    only_behind[10, 32] = 1
    y = torch.sigmoid(net(_path_obs(walled, only_behind), net.initial_hidden(1), torch.zeros(1))[0])[0]
    torch.testing.assert_close(y, torch.full((2,), 32.5 / side), atol=0.02, rtol=0)


def test_context_planes_are_window_shares_of_each_plane():
    from beyond.policies.global_policy import CONTEXT_PLANES, context_planes

    x = torch.zeros(1, INPUT_CHANNELS, 8, 8)
    x[0, category_channel(4), 2, 2] = 1.0  # one cell of category 4
    x[0, EXPLORED_CHANNEL] = 1.0
    x[0, EXPLORED_CHANNEL, 5:, 5:] = 0.0  # a 3 x 3 unseen corner
    x[0, OCCUPIED, 0, 7] = 1.0
    x[0, FRONTIER_CHANNEL, 4, 4] = 1.0
    c = context_planes(x, (3, 5))
    assert c.shape == (1, 2 * CONTEXT_PLANES, 8, 8)
    cat4 = c[0, 4]
    assert cat4[1:4, 1:4].eq(1 / 9).all() and cat4.sum() == pytest.approx(1.0)  # 9 windows hold it
    assert c[0, CONTEXT_PLANES + 4, 2, 2] == pytest.approx(1 / 25)  # the 5 x 5 window
    unseen = c[0, 21]
    assert unseen[6, 6] == pytest.approx(1.0) and unseen[5, 5] == pytest.approx(4 / 9) and unseen[0, 0] == 0
    assert unseen[7, 7] == pytest.approx(4 / 9)  # beyond the crop's edge counts as empty
    assert c[0, 22, 0, 7] == pytest.approx(1 / 9) and c[0, 23, 4, 4] == pytest.approx(1 / 9)


def test_context_term_moves_the_choice_by_what_lies_around_a_frontier(tmp_path):
    from beyond.policies.global_policy import CONTEXT_PLANES

    plain = GlobalPolicyNet(GlobalPolicyConfig(head="spatial")).eval()
    net = GlobalPolicyNet(GlobalPolicyConfig(head="spatial", context_windows=(5,))).eval()
    net.load_state_dict({**plain.state_dict(), "context_weight": net.context_weight.detach()})
    side = net.config.input_side
    occupied, frontier = np.zeros((side, side), np.uint8), np.zeros((side, side), np.uint8)
    frontier[32, 44] = 1  # 12 cells right
    frontier[32, 19] = 1  # 13 cells left ...
    obs = _path_obs(occupied, frontier)
    obs["map"][0, category_channel(7), 30:33, 17:20] = 1  # ... beside nine cells of category 7
    obs["objectgoal"] = torch.tensor([3])

    def choice(model):
        return torch.sigmoid(model(obs, model.initial_hidden(1), torch.zeros(1))[0])[0]

    right = torch.tensor([32.5 / side, 44.5 / side])
    torch.testing.assert_close(choice(net), right, atol=0.02, rtol=0)  # zero weights: the prior's choice
    torch.testing.assert_close(choice(net), choice(plain))
    with torch.no_grad():  # target 3 likes category 7 nearby: the left frontier wins
        net.context_weight[3, 7] = 1.0
    torch.testing.assert_close(choice(net), torch.tensor([32.5 / side, 19.5 / side]), atol=0.02, rtol=0)
    obs["objectgoal"] = torch.tensor([4])  # another target: its own (zero) weights
    torch.testing.assert_close(choice(net), right, atol=0.02, rtol=0)
    obs["map"][0, category_channel(8), 10:13, 10:13] = 1  # far from both frontiers
    with torch.no_grad():  # however large, the context only ranks frontier cells: never a seen cell
        net.context_weight[4, 8] = 1000.0
    torch.testing.assert_close(choice(net), right, atol=0.02, rtol=0)
    assert net.context_weight.shape == (21, CONTEXT_PLANES)
    # the weights round-trip, and files written before the key existed still load (without it)
    save_global_policy(net, tmp_path / "c.pt")
    assert load_global_policy(tmp_path / "c.pt")[0].config.context_windows == (5,)
    save_global_policy(plain, tmp_path / "p.pt")
    obj = torch.load(tmp_path / "p.pt", weights_only=True)
    old = {k: v for k, v in obj["model_config"].items() if k != "context_windows"}
    torch.save(dict(obj, model_config=old), tmp_path / "old.pt")
    assert load_global_policy(tmp_path / "old.pt")[0].config == plain.config
    for bad in ((4,), (0,), (True,)):
        with pytest.raises(ValueError, match="context_windows must be odd integers"):
            GlobalPolicyConfig(head="spatial", context_windows=bad)
    with pytest.raises(ValueError, match="needs head='spatial'"):
        GlobalPolicyConfig(context_windows=(5,))


def test_polar_of_point_matches_episodic_polar():
    from beyond.policies.global_policy import polar_of_point
    from beyond.sim.geometry import episodic_polar

    rng = np.random.default_rng(3)
    points = rng.uniform(0.1, 0.9, (32, 2))
    compass = rng.uniform(-np.pi, np.pi, 32)
    got = polar_of_point(torch.tensor(points), torch.tensor(compass)).numpy()
    half = 6.4  # metres of half the crop's side: any scale, the output is relative to it
    for (r, c), th, (y0, y1) in zip(points, compass, got):
        forward, right = (0.5 - r) * 2 * half, (c - 0.5) * 2 * half  # episodic offset of the crop point
        rho, phi = episodic_polar((0.0, 0.0), th, (forward, right))
        assert y0 == pytest.approx(min(rho / half, 1.0), abs=1e-5)
        assert y1 == pytest.approx((phi / np.pi + 1) / 2, abs=1e-5)


def test_polar_of_point_has_finite_gradients_at_the_agent():
    from beyond.policies.global_policy import polar_of_point

    point = torch.tensor([[0.5, 0.5], [0.3, 0.6]], dtype=torch.float64, requires_grad=True)
    out = polar_of_point(point, torch.tensor([0.4, -1.0], dtype=torch.float64))
    out.sum().backward()
    assert torch.isfinite(out).all() and torch.isfinite(point.grad).all()  # NaN here stopped a training run


def test_spatial_polar_policy_needs_max_rho_at_half_the_crop():
    from beyond.agents.beyond_agent import BeyondAgent, BeyondAgentConfig

    net = GlobalPolicyNet(GlobalPolicyConfig(decoding="polar", head="spatial"))
    BeyondAgent(policy=net, beyond=BeyondAgentConfig(decoding="polar", max_rho=6.4))  # 256 cells x 5 cm / 2
    with pytest.raises(ValueError, match="max_rho"):
        BeyondAgent(policy=net, beyond=BeyondAgentConfig(decoding="polar", max_rho=5.0))
    obs = _obs(3, config=net.config)
    mean, _, _ = net(obs, net.initial_hidden(3), torch.ones(3))
    assert torch.isfinite(mean).all() and mean.shape == (3, 2)
