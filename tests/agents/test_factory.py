"""Agents by name and config: suffixes set config keys, labels name every non-shipped weights
file, weights of the wrong kind or decoding are errors naming their key."""

import shutil
from dataclasses import asdict, replace

import pytest
import torch

from beyond.agents.factory import (AgentConfig, GlobalPolicyWeightsConfig, LocalPlannerConfig, PerceptionConfig,
                                   agent_label, agent_record, build_agent, resolve_agent)
from beyond.config import ConfigError, load_config
from beyond.policies.global_policy_weights import SHIPPED_POLICY, untrained_global_policy
from beyond.policies.planner_weights import SHIPPED_PLANNER
from beyond.sim.config import EnvConfig, SensorConfig

CFG = EnvConfig(sensor=SensorConfig(width=64, height=48, semantic_category=True))


def policy_weights(path) -> AgentConfig:
    return AgentConfig(global_policy=GlobalPolicyWeightsConfig(str(path)))


def test_suffixes_set_config_keys_and_labels_are_canonical():
    name, c = resolve_agent("beyond-polar+k10+learned+direct+nohandover")  # any order
    assert name == "beyond-polar" and c.perception.kind == "learned" and c.local_planner.kind == "learned"
    assert (c.decision_interval, c.target_handover, c.polar_planning) == (10, False, "direct")
    assert agent_label("beyond-polar+k10+learned+direct+nohandover") == "beyond-polar+learned+k10+nohandover+direct"
    assert agent_label("frontier+planner+learned") == "frontier+learned+planner"
    assert agent_label("beyond+sample") == "beyond+sample"
    assert resolve_agent("beyond+sample").config.deterministic is False
    # the same options as config keys give the same agent and label
    keyed = AgentConfig(perception=PerceptionConfig("learned"), decision_interval=10, target_handover=False,
                        polar_planning="direct")
    assert resolve_agent("beyond-polar", keyed) == resolve_agent("beyond-polar+learned+k10+nohandover+direct")
    assert agent_label("beyond", AgentConfig(local_planner=LocalPlannerConfig("greedy"))) == "beyond+greedy"
    assert agent_label("frontier", AgentConfig(local_planner=LocalPlannerConfig("learned"))) == "frontier+planner"
    assert agent_label("frontier", AgentConfig(local_planner=LocalPlannerConfig("greedy"))) == "frontier"


def test_options_an_agent_lacks_do_not_change_it():
    odd = AgentConfig(perception=PerceptionConfig("learned", "some/seg.pt"), decision_interval=7,
                      global_policy=GlobalPolicyWeightsConfig("prior"), polar_planning="direct")
    assert resolve_agent("oracle", odd).config == AgentConfig()
    frontier = resolve_agent("frontier", odd).config
    assert frontier.decision_interval == 1 and frontier.global_policy.weights == "shipped"
    assert frontier.perception.weights == "some/seg.pt"
    assert resolve_agent("beyond", odd).config.polar_planning == "astar"  # Cartesian: no polar planning
    gt = resolve_agent("frontier", AgentConfig(perception=PerceptionConfig("gt", "some/seg.pt"))).config
    assert gt.perception.weights == "shipped"  # ground truth runs no network


def test_the_stall_keys_reach_the_beyond_agent_and_are_checked():
    odd = AgentConfig(stall_steps=12, stall_goal="policy")
    assert resolve_agent("frontier", odd).config.stall_steps == AgentConfig().stall_steps  # no stall rule there
    agent = build_agent("beyond", env=CFG, config=replace(odd, global_policy=GlobalPolicyWeightsConfig("prior")))
    assert (agent.beyond.stall_steps, agent.beyond.stall_goal) == (12, "policy")
    for bad in ({"stall_steps": -1}, {"stall_steps": 2.5}, {"stall_goal": "nearest"}):
        with pytest.raises(ValueError, match=f"agent.{next(iter(bad))}"):
            AgentConfig(**bad)


@pytest.mark.parametrize("bad", ["beyond+planner", "frontier+greedy", "ddppo+greedy", "beyond+k0", "beyond+k3+k4",
                                 "frontier+k10", "beyond+direct", "beyond-polar+direct+direct", "oracle+learned",
                                 "frontier+fast", "nobody"])
def test_unknown_agents_and_suffixes_are_errors(bad):
    with pytest.raises(ValueError, match="unknown agent"):
        resolve_agent(bad)


def test_labels_name_non_shipped_weights_by_their_hash(tmp_path):
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    shutil.copy(SHIPPED_POLICY["polar"], a)
    torch.save({**torch.load(a, weights_only=True), "card": {"other": 1}}, b)
    la, lb = agent_label("beyond-polar", policy_weights(a)), agent_label("beyond-polar", policy_weights(b))
    assert la.startswith("beyond-polar@policy-") and lb.startswith("beyond-polar@policy-") and la != lb
    assert agent_label("beyond-polar", policy_weights(SHIPPED_POLICY["polar"])) == "beyond-polar"  # the shipped file
    assert agent_label("beyond-polar", policy_weights("prior")) == "beyond-polar@policy-prior"
    planner = AgentConfig(local_planner=LocalPlannerConfig("learned", str(a)))
    assert "@planner-" not in agent_label("frontier", planner.with_kinds(local_planner="greedy"))
    record = agent_record("beyond-polar+learned", policy_weights(a))
    assert set(record["weights"]) == {"policy", "seg", "planner"}
    assert record["weights"]["policy"]["path"] == str(a.resolve()) and len(record["weights"]["policy"]["sha256"]) == 64
    assert record["config"]["global_policy"]["weights"] == str(a)


def test_weights_of_another_kind_decoding_or_none_are_named_errors(tmp_path):
    with pytest.raises(ValueError, match=r"agent\.global_policy\.weights.*format 'beyond-planner-weights-v1'"):
        build_agent("beyond", env=CFG, config=policy_weights(SHIPPED_PLANNER))
    with pytest.raises(ValueError, match=r"agent\.global_policy\.weights.*'cartesian' decoding, expected the 'polar'"):
        build_agent("beyond-polar", env=CFG, config=policy_weights(SHIPPED_POLICY["cartesian"]))
    with pytest.raises(ValueError, match=r"agent\.local_planner\.weights.*format"):
        build_agent("frontier+planner", env=CFG,
                    config=AgentConfig(local_planner=LocalPlannerConfig("learned", str(SHIPPED_POLICY["polar"]))))
    with pytest.raises(FileNotFoundError, match=r"agent\.global_policy\.weights.*missing\.pt does not exist"):
        agent_label("beyond", policy_weights(tmp_path / "missing.pt"))
    from beyond.agents.factory import DDPPOWeightsConfig

    with pytest.raises(ValueError, match=r"agent\.ddppo\.weights.*format 'beyond-planner-weights-v1'"):
        build_agent("ddppo", config=AgentConfig(ddppo=DDPPOWeightsConfig(str(SHIPPED_PLANNER))))
    assert agent_label("ddppo", AgentConfig(ddppo=DDPPOWeightsConfig(str(SHIPPED_PLANNER)))).startswith("ddppo@ddppo-")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match=r"agent\.perception\.weights.*corrupt"):
        build_agent("frontier+learned", env=CFG,
                    config=AgentConfig(perception=PerceptionConfig("learned", str(corrupt))))


def test_the_prior_is_the_shipped_architecture_untrained_and_the_same_every_time():
    torch.manual_seed(123)
    a = untrained_global_policy("polar")
    torch.manual_seed(456)
    b = untrained_global_policy("polar")
    shipped = build_agent("beyond-polar", env=CFG).policy
    assert a.config == shipped.config
    sa, sb = a.state_dict(), b.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert any(not torch.equal(sa[k], shipped.state_dict()[k]) for k in sa)
    agent = build_agent("beyond-polar", env=CFG, config=policy_weights("prior"))
    assert all(torch.equal(agent.policy.state_dict()[k], sa[k]) for k in sa)


def test_the_agent_section_of_the_config_file_loads_and_checks_its_keys():
    from beyond.cli import DEFAULT_CONFIG

    c = load_config(AgentConfig, DEFAULT_CONFIG)
    assert c == AgentConfig()  # the file documents the defaults
    c = load_config(AgentConfig, DEFAULT_CONFIG, ["agent.global_policy.weights=prior", "agent.decision_interval=5",
                                                   "agent.perception.kind=learned"])
    assert (c.global_policy.weights, c.decision_interval, c.perception.kind) == ("prior", 5, "learned")
    for bad, match in (("agent.global_policy.weight=x", "unknown key"), ("agent.perception.kind=magic", "kind"),
                       ("agent.decision_interval=0", "decision_interval"), ("agent.polar_planning=fly", "polar"),
                       ("agent.ddppo.weights=prior", "ddppo.weights"), ("agent.target_handover=maybe", "true/false")):
        with pytest.raises(ConfigError, match=match):
            load_config(AgentConfig, DEFAULT_CONFIG, [bad])


def test_config_dicts_round_trip_for_replays():
    from beyond.config import from_dict

    c = replace(AgentConfig(), perception=PerceptionConfig("learned", "x.pt"), decision_interval=3)
    assert from_dict(AgentConfig, asdict(c), "agent") == c


def test_a_check_network_is_named_in_the_label_and_record_and_ignored_without_learned_labels(tmp_path):
    from beyond.perception.seg_weights import SHIPPED_WEIGHTS

    check = tmp_path / "check.pt"
    shutil.copy(SHIPPED_WEIGHTS, check)
    c = AgentConfig(perception=PerceptionConfig(check_weights=str(check)))
    label = agent_label("frontier+learned", c)
    assert label.startswith("frontier+learned@seg_check-")
    assert agent_label("frontier", c) == "frontier"  # ground-truth labels have no network to check
    record = agent_record("beyond+learned", c)
    assert set(record["weights"]) == {"seg", "seg_check", "policy", "planner"}
    assert record["weights"]["seg_check"]["path"] == str(check.resolve())
    agent = build_agent("frontier+learned", env=CFG, config=c)
    assert agent.perception.check_model is not None
    assert build_agent("frontier+learned", env=CFG).perception.check_model is None
    for bad in ("shipped", "prior", ""):
        with pytest.raises(ValueError, match=r"agent\.perception\.check_weights"):
            PerceptionConfig(check_weights=bad)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match=r"agent\.perception\.check_weights.*corrupt"):
        build_agent("frontier+learned", env=CFG, config=AgentConfig(perception=PerceptionConfig(check_weights=str(corrupt))))
