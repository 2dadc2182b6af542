import pytest
import torch
from torch.nn import functional as F

from beyond.policies.planner_net import PlannerNet, PlannerNetConfig, frames_to_input, goal_features
from beyond.policies.planner_weights import PLANNER_FORMAT, load_planner, save_planner

SMALL = PlannerNetConfig(input_size=(36, 48), conv_widths=(8, 8, 8), visual_features=16, goal_features=8,
                         action_embedding=4, hidden_size=16)


def _obs(b, h=36, w=48, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"rgb": torch.randint(0, 256, (b, h, w, 3), dtype=torch.uint8, generator=g),
            "depth": torch.rand(b, h, w, 1, generator=g), "pointgoal": torch.rand(b, 2, generator=g) * 3,
            "prev_action": torch.randint(0, 5, (b,), generator=g)}


def test_frames_are_area_averaged_to_the_input_size():
    obs = _obs(2, 72, 96)
    x = frames_to_input(obs["rgb"], obs["depth"], (36, 48))
    ref = F.avg_pool2d(torch.cat([obs["rgb"].permute(0, 3, 1, 2).float() / 255, obs["depth"].permute(0, 3, 1, 2)], 1), 2)
    assert x.shape == (2, 4, 36, 48)
    torch.testing.assert_close(x, ref, atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="not a multiple"):
        frames_to_input(obs["rgb"][:, :70], obs["depth"][:, :70], (36, 48))


def test_goal_features_have_no_wraparound():
    a = goal_features(torch.tensor([[2.0, 3.14159]]), 10.0)
    b = goal_features(torch.tensor([[2.0, -3.14159]]), 10.0)
    torch.testing.assert_close(a, b, atol=1e-4, rtol=0)
    assert goal_features(torch.tensor([[50.0, 0.0]]), 10.0)[0, 0] == 2.0  # clipped


def test_evaluate_actions_replays_the_step_by_step_rollout():
    """The sequence pass of the PPO update gives the rollout's log-probabilities and values,
    including the reset of the hidden state where an episode starts (mask 0)."""
    torch.manual_seed(0)
    net = PlannerNet(SMALL).eval()
    T, n = 5, 3
    obs = [_obs(n, seed=t) for t in range(T)]
    masks = torch.ones(T, n)
    masks[2, 1] = 0.0  # env 1 starts a new episode at step 2
    h = torch.randn(n, SMALL.hidden_size)
    h0 = h.clone()
    logps, values, actions = [], [], []
    for t in range(T):
        logits, v, h = net(obs[t], h, masks[t])
        a = logits.argmax(1)
        logps.append(torch.log_softmax(logits, 1).gather(1, a[:, None])[:, 0])
        values.append(v)
        actions.append(a)
    flat = {k: torch.cat([o[k] for o in obs]) for k in obs[0]}
    lp, ent, val = net.evaluate_actions(flat, h0, masks, torch.cat(actions))
    torch.testing.assert_close(lp, torch.cat(logps), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(val, torch.cat(values), atol=1e-5, rtol=1e-5)
    assert (ent > 0).all()
    # without the mask the replay would differ: the reset is really applied
    lp2, _, _ = net.evaluate_actions(flat, h0, torch.ones(T, n), torch.cat(actions))
    assert not torch.allclose(lp2[2 * n + 1:], lp[2 * n + 1:], atol=1e-6)


def test_weights_round_trip_and_strict_loading(tmp_path):
    torch.manual_seed(1)
    net = PlannerNet(SMALL).eval()
    save_planner(net, tmp_path / "p.pt", card={"success": 0.5})
    loaded, card = load_planner(tmp_path / "p.pt")
    assert card == {"success": 0.5} and loaded.config == SMALL
    o = _obs(2)
    h, m = net.initial_hidden(2), torch.ones(2)
    torch.testing.assert_close(net(o, h, m)[0], loaded(o, h, m)[0], atol=2e-2, rtol=0)  # float16 weights
    obj = torch.load(tmp_path / "p.pt", weights_only=True)
    bad = dict(obj, state_dict={k: v for k, v in obj["state_dict"].items() if k != "actor.bias"})
    torch.save(bad, tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="missing.*actor.bias"):
        load_planner(tmp_path / "missing.pt")
    bad = dict(obj, state_dict={**obj["state_dict"], "actor.weight": torch.zeros(4, 3)})
    torch.save(bad, tmp_path / "shape.pt")
    with pytest.raises(ValueError, match="actor.weight has shape"):
        load_planner(tmp_path / "shape.pt")
    torch.save(dict(obj, format="beyond-seg-weights-v1"), tmp_path / "seg.pt")
    with pytest.raises(ValueError, match=PLANNER_FORMAT):
        load_planner(tmp_path / "seg.pt")
    torch.save(dict(obj, model_config={**obj["model_config"], "extra": 1}), tmp_path / "cfg.pt")
    with pytest.raises(ValueError, match="another architecture"):
        load_planner(tmp_path / "cfg.pt")
    (tmp_path / "trunc.pt").write_bytes((tmp_path / "p.pt").read_bytes()[:100])
    with pytest.raises(ValueError, match="corrupt"):
        load_planner(tmp_path / "trunc.pt")


def test_config_validation():
    with pytest.raises(ValueError):
        PlannerNetConfig(input_size=(20, 20))
    with pytest.raises(ValueError):
        PlannerNetConfig(hidden_size=0)


def test_bench_planner_reports_the_shipped_network(capsys):
    import json

    from beyond.cli import main

    assert main(["bench", "planner", "--quick", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["resolution"] == [640, 480] and result["network_input"] == [80, 60]
    assert result["ms_per_step"] > 0 and result["threads"] == 1 and result["weights"] == "shipped"
