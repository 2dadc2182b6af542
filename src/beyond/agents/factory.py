"""Agents by name and config, for the evaluation runner, the tools and the command line.

An agent is a base name (``AGENT_NAMES``) and an ``AgentConfig`` (the ``agent:`` section of
``configs/objectnav.yaml``: which perception, local planner and weights, and the BEyond agents'
options). Short suffixes on the name set config keys, for results that read at a glance:
``+learned`` perception.kind=learned; ``+planner`` / ``+greedy`` local_planner.kind (the other one
than the agent's own); ``+k<N>`` decision_interval=N; ``+nohandover`` target_handover=false;
``+direct`` (beyond-polar) polar_planning=direct; ``+sample`` deterministic=false. ``agent_label``
is the canonical short name of an agent and its config: the suffixes, then ``@<part>-<hash>`` for
every weights file that is not the shipped one (``@policy-prior`` for the untrained policy), so two
weights files of one agent never share a results file.

An explicit if/elif on purpose: every agent the tools can build is listed here, in one place.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

from beyond.agents.base import Agent
from beyond.sim.config import EnvConfig

AGENT_NAMES = ("random", "oracle", "frontier", "frontier-oracle", "ddppo", "beyond", "beyond-polar")
BEYOND_AGENTS = {"beyond": "cartesian", "beyond-polar": "polar"}  # name -> the policy's decoding
PERCEPTIONS = ("gt", "learned")
LOCAL_PLANNERS = ("greedy", "learned")
LOCAL_PLANNER_CHOICES = ("default", *LOCAL_PLANNERS)  # default: the agent's own (PERCEIVING_AGENTS)
POLAR_PLANNING = ("astar", "direct")  # AgentConfig.polar_planning, BeyondAgentConfig.polar_planning
STALL_GOALS = ("policy", "frontier")  # AgentConfig.stall_goal, BeyondAgentConfig.stall_goal
# Agents built of the modular parts, and the local planner each has unless told otherwise: the
# frontier agent the greedy controller, the BEyond agents the learned planner (the paper's).
# frontier-oracle: the frontier agent exploring towards the goal by ground truth (a measurement).
PERCEIVING_AGENTS = {"frontier": "greedy", "frontier-oracle": "greedy", "beyond": "learned", "beyond-polar": "learned"}
SHIPPED, PRIOR, NONE = "shipped", "prior", "none"
LEARNED_STOP_MIN_PIXELS = 1000  # at 640x480; chosen on the segmentation val frames (model card)
# The learned planner's local goal, metres along the A* path (the greedy controller's is
# ModularAgentConfig.local_goal_distance); chosen on val scenes 0-9 (docs/models/local_planner.md).
LEARNED_PLANNER_LOCAL_GOAL = 2.5


def _check_weights(value, key: str, allowed=(SHIPPED,)) -> None:
    if not isinstance(value, str) or not value.strip() or (value in (PRIOR, SHIPPED) and value not in allowed):
        raise ValueError(f"{key} must be {' or '.join(repr(a) for a in allowed)} or a weights file path, got {value!r}"
                         + (" (the prior is the global policy's)" if value == PRIOR else ""))


@dataclass(frozen=True)
class PerceptionConfig:
    """``agent.perception``: per-pixel goal categories."""

    kind: str = "gt"  # gt: the simulator's labels; learned: a segmentation network
    weights: str = SHIPPED  # learned: "shipped" or a weights file (beyond train-seg's model.pt)
    # learned: a second network that must also label the stop pixels the target before a STOP
    # ("none": only the mirror image's second opinion); a weights file of beyond train-seg
    check_weights: str = NONE
    # learned: the stop check (beyond.perception.stop_check), a classifier of the region a STOP
    # would rest on, whose weights file holds its threshold; "none": no check
    stop_check: str = NONE
    # learned: before a STOP, turn toward what fired the stop rule and STOP only if it fires again
    # (ModularAgentConfig.confirm_stop); chosen on val 0-19, checked on val 20-39 (segmentation card)
    confirm_stop: bool = True

    def __post_init__(self):
        if self.kind not in PERCEPTIONS:
            raise ValueError(f"agent.perception.kind must be one of {', '.join(PERCEPTIONS)}, got {self.kind!r}")
        _check_weights(self.weights, "agent.perception.weights")
        if self.check_weights != NONE:
            _check_weights(self.check_weights, "agent.perception.check_weights", allowed=(NONE,))
        if self.stop_check != NONE:
            _check_weights(self.stop_check, "agent.perception.stop_check", allowed=(NONE,))
        if not isinstance(self.confirm_stop, bool):
            raise ValueError(f"agent.perception.confirm_stop must be true or false, got {self.confirm_stop!r}")


@dataclass(frozen=True)
class LocalPlannerConfig:
    """``agent.local_planner``: what follows the A* path."""

    # default: the agent's own (frontier greedy, beyond learned); greedy: the turn-then-step
    # controller; learned: a DD-PPO PointNav network
    kind: str = "default"
    weights: str = SHIPPED  # learned: "shipped" or a weights file (beyond train-planner's best.pt)

    def __post_init__(self):
        if self.kind not in LOCAL_PLANNER_CHOICES:
            raise ValueError(f"agent.local_planner.kind must be one of {', '.join(LOCAL_PLANNER_CHOICES)}, "
                             f"got {self.kind!r}")
        _check_weights(self.weights, "agent.local_planner.weights")


@dataclass(frozen=True)
class GlobalPolicyWeightsConfig:
    """``agent.global_policy``: the BEyond agents' policy."""

    # "shipped"; "prior": the untrained network of the shipped architecture (its spatial head's
    # built-in nearest-frontier-by-path rule); or a weights file of the agent's decoding
    weights: str = SHIPPED

    def __post_init__(self):
        _check_weights(self.weights, "agent.global_policy.weights", (SHIPPED, PRIOR))


@dataclass(frozen=True)
class DDPPOWeightsConfig:
    """``agent.ddppo``: the end-to-end baseline's network."""

    weights: str = SHIPPED  # "shipped" or a weights file (beyond train-ddppo's best.pt)

    def __post_init__(self):
        _check_weights(self.weights, "agent.ddppo.weights")


@dataclass(frozen=True)
class AgentConfig:
    """Every option of the agents (the ``agent:`` section of ``configs/objectnav.yaml``, where each
    key is documented). Options an agent does not have are ignored by it (``resolve_agent`` resets
    them, so they never change its results file or header)."""

    SECTION = "agent"
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    local_planner: LocalPlannerConfig = field(default_factory=LocalPlannerConfig)
    global_policy: GlobalPolicyWeightsConfig = field(default_factory=GlobalPolicyWeightsConfig)
    ddppo: DDPPOWeightsConfig = field(default_factory=DDPPOWeightsConfig)
    decision_interval: int = 1  # BEyond: simulator steps between two decisions (the paper's 1)
    target_handover: bool = True  # BEyond: a mapped target takes over from the policy's goal
    polar_planning: str = "astar"  # beyond-polar: astar, or direct (the polar goal to the planner: the paper's)
    deterministic: bool = True  # BEyond: the Gaussian's mean; false samples it (seeded per episode)
    # BEyond: navigation steps within 0.75 m of one spot after which the stall_goal leads for 20
    # steps (frontier: the nearest frontier; policy: the policy's goal kept); 0 = off. On val 0-19
    # with learned labels 40 changed nothing (0.880 / 0.472 against 0.880 / 0.471, no stuck
    # time-out either way); it ended 4 of the 14 time-outs of held-out val 20-39 in success.
    stall_steps: int = 40
    stall_goal: str = "frontier"
    # Frontier and BEyond: on the episode's last step, where a time-out is a failure whatever the
    # agent does, STOP if a mapped target is within reach (ModularAgentConfig.last_step_stop)
    last_step_stop: bool = False

    def __post_init__(self):
        if not isinstance(self.last_step_stop, bool):
            raise ValueError(f"agent.last_step_stop must be true or false, got {self.last_step_stop!r}")
        if isinstance(self.stall_steps, bool) or not isinstance(self.stall_steps, int) or self.stall_steps < 0:
            raise ValueError(f"agent.stall_steps must be an integer >= 0 (0: off), got {self.stall_steps!r}")
        if self.stall_goal not in STALL_GOALS:
            raise ValueError(f"agent.stall_goal must be one of {', '.join(STALL_GOALS)}, got {self.stall_goal!r}")
        if isinstance(self.decision_interval, bool) or not isinstance(self.decision_interval, int) \
                or self.decision_interval < 1:
            raise ValueError(f"agent.decision_interval must be an integer >= 1, got {self.decision_interval!r}")
        if self.polar_planning not in POLAR_PLANNING:
            raise ValueError(f"agent.polar_planning must be one of {', '.join(POLAR_PLANNING)}, "
                             f"got {self.polar_planning!r}")
        for name, cls in (("perception", PerceptionConfig), ("local_planner", LocalPlannerConfig),
                          ("global_policy", GlobalPolicyWeightsConfig), ("ddppo", DDPPOWeightsConfig)):
            if not isinstance(getattr(self, name), cls):
                raise TypeError(f"agent.{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")

    def with_kinds(self, perception: str | None = None, local_planner: str | None = None) -> "AgentConfig":
        """This config with ``perception.kind`` / ``local_planner.kind`` replaced where given
        (``beyond eval --perception / --local-planner``)."""
        out = self
        if perception is not None:
            out = replace(out, perception=replace(out.perception, kind=perception))
        if local_planner is not None:
            out = replace(out, local_planner=replace(out.local_planner, kind=local_planner))
        return out


# ---- names ------------------------------------------------------------------------------------
class ResolvedAgent(NamedTuple):
    name: str  # one of AGENT_NAMES
    config: AgentConfig  # the agent's own options: kinds concrete, options it lacks at their defaults


def _suffix_error(spec: str, name: str, what: str) -> ValueError:
    return ValueError(
        f"unknown agent {spec!r}: {what}. Suffixes: '+learned' (learned segmentation) for "
        f"{', '.join(PERCEIVING_AGENTS)}; '+planner' (the learned local planner) for frontier, '+greedy' (the "
        f"greedy controller) for beyond and beyond-polar; '+k<N>' (a decision every N steps), '+nohandover' and "
        f"'+sample' for beyond and beyond-polar; '+direct' for beyond-polar; each at most once "
        f"(agents: {', '.join(AGENT_NAMES)})")


def resolve_agent(spec: str, config: AgentConfig | None = None) -> ResolvedAgent:
    """The base name of ``spec`` (a name of ``AGENT_NAMES`` with optional suffixes, see the module
    docstring) and the agent's effective config: ``config`` with the suffixes applied, the
    "default" local planner made the agent's own, a weights path of a shipped file read as
    "shipped", and every option the agent does not have reset to its default."""
    config = AgentConfig() if config is None else config
    if not isinstance(config, AgentConfig):
        raise TypeError(f"config must be an AgentConfig, got {type(config).__name__}")
    name, *mods = str(spec).split("+")
    if name not in AGENT_NAMES:
        raise ValueError(f"unknown agent {spec!r}; expected one of {', '.join(AGENT_NAMES)} (with suffixes for "
                         f"{', '.join(PERCEIVING_AGENTS)})")
    c = config
    if len(set(mods)) < len(mods):
        raise _suffix_error(spec, name, "a suffix is given twice")
    intervals = [m for m in mods if m[:1] == "k" and m[1:].isdigit()]
    if len(intervals) > 1:
        raise _suffix_error(spec, name, "'+k<N>' is given twice")
    for m in mods:
        beyond = name in BEYOND_AGENTS
        if name not in PERCEIVING_AGENTS:
            raise _suffix_error(spec, name, f"{name} takes no suffixes")
        if m == "learned":
            c = c.with_kinds(perception="learned")
        elif m in ("planner", "greedy") and PERCEIVING_AGENTS[name] != ("learned" if m == "planner" else "greedy"):
            c = c.with_kinds(local_planner="learned" if m == "planner" else "greedy")
        elif beyond and m == "nohandover":
            c = replace(c, target_handover=False)
        elif beyond and m == "sample":
            c = replace(c, deterministic=False)
        elif name == "beyond-polar" and m == "direct":
            c = replace(c, polar_planning="direct")
        elif beyond and m in intervals and int(m[1:]) >= 1:
            c = replace(c, decision_interval=int(m[1:]))
        else:
            raise _suffix_error(spec, name, f"{m!r} does not apply to {name}")
    return ResolvedAgent(name, _own_options(name, c))


def _own_options(name: str, c: AgentConfig) -> AgentConfig:
    default = AgentConfig()
    if name == "ddppo":
        return replace(default, ddppo=DDPPOWeightsConfig(_shipped_or(c.ddppo.weights, "ddppo", name)))
    if name not in PERCEIVING_AGENTS:
        return default
    kind = c.local_planner.kind if c.local_planner.kind != "default" else PERCEIVING_AGENTS[name]
    learned = c.perception.kind == "learned"
    perception = PerceptionConfig(c.perception.kind, _shipped_or(c.perception.weights, "seg", name) if learned
                                  else SHIPPED, c.perception.check_weights if learned else NONE,
                                  c.perception.stop_check if learned else NONE,
                                  c.perception.confirm_stop if learned else PerceptionConfig.confirm_stop)
    planner = LocalPlannerConfig(kind, SHIPPED if kind == "greedy" else _shipped_or(c.local_planner.weights,
                                                                                     "planner", name))
    out = replace(default, perception=perception, local_planner=planner, last_step_stop=c.last_step_stop)
    if name in BEYOND_AGENTS:
        policy = GlobalPolicyWeightsConfig(_shipped_or(c.global_policy.weights, "policy", name))
        out = replace(out, global_policy=policy,
                      decision_interval=c.decision_interval, target_handover=c.target_handover,
                      deterministic=c.deterministic, stall_steps=c.stall_steps, stall_goal=c.stall_goal,
                      polar_planning=c.polar_planning if name == "beyond-polar" else default.polar_planning)
    return out


def shipped_weights_path(part: str, name: str) -> Path:
    """The packaged weights file of ``part`` (seg, planner, policy, ddppo) for agent ``name``."""
    if part in ("seg", "seg_check"):
        from beyond.perception.seg_weights import SHIPPED_WEIGHTS

        return SHIPPED_WEIGHTS
    if part == "planner":
        from beyond.policies.planner_weights import SHIPPED_PLANNER

        return SHIPPED_PLANNER
    if part == "ddppo":
        from beyond.policies.planner_weights import SHIPPED_OBJECTNAV

        return SHIPPED_OBJECTNAV
    if part == "policy":
        from beyond.policies.global_policy_weights import SHIPPED_POLICY

        return SHIPPED_POLICY[BEYOND_AGENTS[name]]
    raise ValueError(f"unknown weights part {part!r}")


WEIGHTS_KEYS = {"seg": "agent.perception.weights", "seg_check": "agent.perception.check_weights",
                "stop_check": "agent.perception.stop_check", "planner": "agent.local_planner.weights",
                "policy": "agent.global_policy.weights", "ddppo": "agent.ddppo.weights"}


def _shipped_or(weights: str, part: str, name: str) -> str:
    """``weights``, or "shipped" when it names the shipped file itself."""
    if weights in (SHIPPED, PRIOR):
        return weights
    try:
        if Path(weights).resolve() == shipped_weights_path(part, name).resolve():
            return SHIPPED
    except OSError:
        pass
    return weights


def used_weights(resolved: ResolvedAgent) -> dict[str, str]:
    """{part: weights} of the learned parts the agent runs (seg, planner, policy, ddppo)."""
    name, c = resolved
    out = {}
    if name in BEYOND_AGENTS:
        out["policy"] = c.global_policy.weights
    if name in PERCEIVING_AGENTS and c.perception.kind == "learned":
        out["seg"] = c.perception.weights
        if c.perception.check_weights != NONE:
            out["seg_check"] = c.perception.check_weights
        if c.perception.stop_check != NONE:
            out["stop_check"] = c.perception.stop_check
    if name in PERCEIVING_AGENTS and c.local_planner.kind == "learned":
        out["planner"] = c.local_planner.weights
    if name == "ddppo":
        out["ddppo"] = c.ddppo.weights
    return out


def file_or_default(weights: str) -> str | None:
    """A weights value as the loaders take it: None (their shipped default) for "shipped"."""
    return None if weights == SHIPPED else weights


def weights_file(weights: str, part: str, name: str) -> Path | None:
    """The file behind a weights value (None for the prior); a missing file is an error naming its key."""
    if weights == PRIOR:
        return None
    path = shipped_weights_path(part, name) if weights == SHIPPED else Path(weights)
    if not path.is_file():
        what = "the shipped weights" if weights == SHIPPED else "the weights file"
        raise FileNotFoundError(f"{WEIGHTS_KEYS[part]}: {what} {path} does not exist")
    return path


@lru_cache(maxsize=32)
def _sha256(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file (cached per path, size and modification time)."""
    st = os.stat(path)
    return _sha256(str(Path(path).resolve()), st.st_size, st.st_mtime_ns)


def agent_label(spec: str, config: AgentConfig | None = None) -> str:
    """The canonical short name of an agent and its config (the results file's name, see the
    module docstring): e.g. ``beyond-polar+learned+k10@policy-1a2b3c4d``."""
    resolved = resolve_agent(spec, config)
    name, c = resolved
    out = name
    if name in PERCEIVING_AGENTS:
        out += "+learned" if c.perception.kind == "learned" else ""
        if c.local_planner.kind != PERCEIVING_AGENTS[name]:
            out += "+planner" if c.local_planner.kind == "learned" else "+greedy"
    if name in BEYOND_AGENTS:
        out += f"+k{c.decision_interval}" if c.decision_interval != AgentConfig.decision_interval else ""
        out += "" if c.target_handover else "+nohandover"
        out += "+direct" if c.polar_planning == "direct" else ""
        out += "" if c.deterministic else "+sample"
    for part, weights in used_weights(resolved).items():
        if weights == PRIOR:
            out += f"@{part}-prior"
        elif weights != SHIPPED:
            out += f"@{part}-{file_sha256(weights_file(weights, part, name))[:8]}"
    return out


def agent_record(spec: str, config: AgentConfig | None = None) -> dict:
    """What identifies an agent in a results header: its label, base name, effective config and,
    for each learned part, the weights (value, absolute path, SHA-256)."""
    resolved = resolve_agent(spec, config)
    weights = {}
    for part, value in used_weights(resolved).items():
        path = weights_file(value, part, resolved.name)
        weights[part] = {"weights": value, "path": None if path is None else str(path.resolve()),
                         "sha256": None if path is None else file_sha256(path)}
    return {"label": agent_label(spec, config), "name": resolved.name, "config": asdict(resolved.config),
            "weights": weights}


# ---- building ---------------------------------------------------------------------------------
def learned_map_config():
    """The map of agents with learned segmentation."""
    from beyond.mapping.semantic_map import MapConfig

    # Label votes confirm the stop decision. Points above door height are left out: the network
    # takes some door lintels for pictures or cabinets, and such a point closes the doorway on the
    # occupancy channel A* plans on (label -1 points stop there already, MapConfig.obstacle_max_height).
    # Only points within 3.5 m mark the floor explored: the network recalls 0.41 of goal pixels
    # beyond 3.5 m (0.80 within 1.5 m), so the frontier leads the agent nearer what it saw far.
    return MapConfig(label_votes=True, max_height=MapConfig.obstacle_max_height, explored_max_depth=3.5)


def _loaded(part: str, weights: str, load):
    """``load()``, with a weights error named by its config key."""
    try:
        return load()
    except (ValueError, FileNotFoundError) as e:
        raise type(e)(f"{WEIGHTS_KEYS[part]}: {e}") from None


def build_perception(perception: str, weights: str = SHIPPED, check_weights: str = NONE, stop_check: str = NONE,
                     sensor=None):
    if perception == "gt":
        from beyond.perception.ground_truth import GroundTruthPerception

        return GroundTruthPerception()
    if perception == "learned":
        from beyond.perception.learned import LearnedPerception, cached_weights

        check = None
        if check_weights != NONE:
            check = _loaded("seg_check", check_weights, lambda: cached_weights(str(Path(check_weights).resolve())))
        checker = None
        if stop_check != NONE:
            checker = _loaded("stop_check", stop_check, lambda: cached_stop_check(str(Path(stop_check).resolve()), sensor))
        return _loaded("seg", weights, lambda: LearnedPerception(file_or_default(weights), check_model=check,
                                                                 stop_check=checker))
    raise ValueError(f"unknown perception {perception!r}; expected one of {', '.join(PERCEPTIONS)}")


@lru_cache(maxsize=4)
def cached_stop_check(path: str, sensor):
    """The stop check of a weights file, at the threshold its card holds (loaded once per process)."""
    from beyond.perception.stop_check import StopCheck, load_check_weights
    from beyond.sim.config import SensorConfig

    model, card = load_check_weights(path)
    if "threshold" not in card:
        raise ValueError(f"{path}: the card holds no threshold (train it with beyond train-stop-check)")
    return StopCheck(model, sensor if sensor is not None else SensorConfig(), float(card["threshold"]))


@lru_cache(maxsize=4)
def cached_global_policy(decoding: str, weights: str = SHIPPED):
    """The global policy of ``decoding`` in ``weights`` ("shipped", "prior" or a file), loaded
    once per process (agents are built per episode; inference only, so they share it)."""
    from beyond.policies.global_policy_weights import load_global_policy, untrained_global_policy

    if weights == PRIOR:
        return untrained_global_policy(decoding)
    return _loaded("policy", weights, lambda: load_global_policy(file_or_default(weights), decoding=decoding)[0])


def build_beyond_agent(env: EnvConfig, beyond=None, perception: str = "gt", local_planner: str = "learned",
                       policy=None, *, perception_weights: str = SHIPPED, planner_weights: str = SHIPPED,
                       check_weights: str = NONE, stop_check: str = NONE, seed: int = 0, policy_config=None,
                       last_step_stop: bool = False, confirm_stop: bool = PerceptionConfig.confirm_stop):
    """The BEyond agent (``beyond.agents.beyond_agent``) with ``perception`` ("gt" or "learned") and
    ``local_planner`` ("learned": a planner with its 2.5 m local goal, or "greedy"), driven by
    ``policy`` (a ``GlobalPolicyNet``), or by a training environment when None (whose network's
    ``policy_config`` sets the agent's policy input). The evaluation and the training environment
    both build it here, so they run the same agent."""
    from beyond.agents.beyond_agent import BeyondAgent, BeyondAgentConfig

    return BeyondAgent(policy, sensor=env.sensor, task=env.task, beyond=beyond or BeyondAgentConfig(), seed=seed,
                       policy_config=policy_config,
                       **modular_parts(perception, local_planner, perception_weights, planner_weights,
                                       check_weights, stop_check, env.sensor, last_step_stop, confirm_stop))


def modular_parts(perception: str, local_planner: str, perception_weights: str = SHIPPED,
                  planner_weights: str = SHIPPED, check_weights: str = NONE, stop_check: str = NONE,
                  sensor=None, last_step_stop: bool = False,
                  confirm_stop: bool = PerceptionConfig.confirm_stop) -> dict:
    """The constructor arguments of a modular agent (frontier, BEyond) for ``perception`` and
    ``local_planner`` (and their weights): learned labels make mistakes that ground truth does
    not, so a stop needs a larger confident target (``StopRuleConfig.min_pixels``), the other
    views of the same place must agree with it (the map's label votes), and a second view may be
    asked to confirm it (``confirm_stop``, learned labels only); the learned planner follows
    a local goal further along the path than the greedy controller."""
    from beyond.agents.modular import ModularAgentConfig
    from beyond.agents.stop_rule import StopRuleConfig

    if local_planner not in LOCAL_PLANNERS:
        raise ValueError(f"unknown local planner {local_planner!r}; expected one of {', '.join(LOCAL_PLANNERS)}")
    parts = {"perception": build_perception(perception, perception_weights, check_weights, stop_check, sensor),
             "controller": None,
             "config": ModularAgentConfig(last_step_stop=last_step_stop)}
    if local_planner == "learned":
        from beyond.policies.local_planner import LearnedPlanner

        w = planner_weights
        parts["controller"] = _loaded("planner", w, lambda: LearnedPlanner(file_or_default(w)))
        parts["config"] = replace(parts["config"], local_goal_distance=LEARNED_PLANNER_LOCAL_GOAL)
    if perception == "learned":
        parts["config"] = replace(parts["config"], confirm_stop=confirm_stop)
        parts["stop_config"] = StopRuleConfig(min_pixels=LEARNED_STOP_MIN_PIXELS)
        parts["map_config"] = learned_map_config()
    return parts


def build_agent(spec: str, seed: int = 0, env: EnvConfig = EnvConfig(), config: AgentConfig | None = None) -> Agent:
    """A fresh agent: ``spec`` is a name of ``AGENT_NAMES`` with optional suffixes (module
    docstring), ``config`` the agents' options (``AgentConfig``; the suffixes win over it).
    ``seed`` seeds agents that draw random numbers (the others ignore it); ``env`` is the
    environment's config: the agents' camera geometry and step sizes are its sensor's and task's."""
    if not isinstance(env, EnvConfig):
        raise TypeError(f"env must be an EnvConfig, got {type(env).__name__}")
    name, c = resolve_agent(spec, config)
    if name == "random":
        from beyond.agents.random_agent import RandomAgent

        return RandomAgent(seed=seed)
    elif name == "oracle":
        from beyond.agents.oracle_agent import OracleAgent

        return OracleAgent()
    elif name in ("frontier", "frontier-oracle"):
        from beyond.agents.frontier import FrontierAgent
        from beyond.agents.frontier_oracle import OracleInformedFrontierAgent

        cls = FrontierAgent if name == "frontier" else OracleInformedFrontierAgent
        return cls(sensor=env.sensor, task=env.task,
                   **modular_parts(c.perception.kind, c.local_planner.kind, c.perception.weights,
                                   c.local_planner.weights, c.perception.check_weights, c.perception.stop_check,
                                   env.sensor, c.last_step_stop, c.perception.confirm_stop))
    elif name in BEYOND_AGENTS:
        from beyond.agents.beyond_agent import BeyondAgentConfig

        decoding = BEYOND_AGENTS[name]
        weights = c.global_policy.weights
        key = weights if weights in (SHIPPED, PRIOR) else str(Path(weights).resolve())
        policy = cached_global_policy(decoding, key)
        beyond = BeyondAgentConfig(decoding=decoding, target_handover=c.target_handover,
                                   decision_interval=c.decision_interval, polar_planning=c.polar_planning,
                                   deterministic=c.deterministic, stall_steps=c.stall_steps,
                                   stall_goal=c.stall_goal)
        return build_beyond_agent(env, beyond, c.perception.kind, c.local_planner.kind, policy,
                                  perception_weights=c.perception.weights, planner_weights=c.local_planner.weights,
                                  check_weights=c.perception.check_weights, stop_check=c.perception.stop_check,
                                  seed=seed, last_step_stop=c.last_step_stop,
                                  confirm_stop=c.perception.confirm_stop)
    elif name == "ddppo":
        from beyond.agents.ddppo_agent import DDPPOAgent

        w = c.ddppo.weights
        return _loaded("ddppo", w, lambda: DDPPOAgent(file_or_default(w)))
    raise ValueError(f"unknown agent {name!r}; expected one of {', '.join(AGENT_NAMES)}")  # pragma: no cover
