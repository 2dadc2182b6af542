# Habitat Challenge 2021 ObjectNav settings (SPEC.md section 1) for the embedded simulator.
env:
  sensor:
    width: 640
    height: 480
    hfov: 79.0
    sensor_height: 0.88
    min_depth: 0.5
    max_depth: 5.0
    normalize_depth: true
    semantic: false
    semantic_category: false
  task:
    max_steps: 500
    success_distance: 0.1
    forward_step: 0.25
    turn_angle: 30.0
    tilt_angle: 30.0
    max_tilt: 60.0
    agent_radius: 0.18
    agent_height: 0.88
  episodes:
    split: val
    num_scenes: 5
    first_scene: 0
    episodes_per_scene: 10
    min_geodesic: 1.0
    max_geodesic: 30.0
    categories: []           # empty: all of the category set's
    seed: 0
    category_set: mp3d       # mp3d: the 21 MP3D ObjectNav categories; hm3d: HM3D's 6 (its task ids in the file)
# The agents' options (beyond eval, show, bench): every key can be overridden on the command line,
# e.g. --set agent.global_policy.weights=runs/policy_polar/best.pt. Agent-name suffixes set some
# of them (beyond+learned+k10: perception.kind=learned, decision_interval=10); an agent ignores the
# keys of parts it does not have. Non-shipped weights are named in the results file
# (beyond-polar@policy-1a2b3c4d.jsonl) and every weights file's SHA-256 is in its header.
agent:
  perception:
    kind: gt                 # gt: the simulator's labels; learned: a segmentation network (suffix +learned)
    weights: shipped         # learned: shipped, or a weights file (beyond train-seg: runs/seg/model.pt)
    check_weights: none      # learned: none, or a second network's weights file that must also label
                             #   the stop pixels the target before a STOP (with the mirror image)
    stop_check: none         # learned: none, or a stop-check weights file (beyond train-stop-check): a
                             #   classifier of the region a STOP would rest on, which can veto it
    confirm_stop: true       # learned: before a STOP, turn toward what fired the stop rule and STOP only
                             #   if the new view fires it too (else set that place aside for 100 steps)
  local_planner:
    kind: default            # default: the agent's own (frontier greedy, beyond learned); greedy; learned
    weights: shipped         # learned: shipped, or a weights file (beyond train-planner: runs/planner/best.pt)
  global_policy:             # the BEyond agents (beyond: Cartesian, beyond-polar: polar)
    weights: shipped         # shipped; prior (the untrained network: nearest frontier by path); or a
                             #   weights file of the agent's decoding (beyond train-policy: runs/policy_polar/best.pt)
  ddppo:
    weights: shipped         # shipped, or a weights file (beyond train-ddppo: runs/ddppo/best.pt)
  decision_interval: 1       # BEyond: simulator steps between two decisions (the paper's 1; suffix +k<N>)
  target_handover: true      # BEyond: a mapped target takes over from the policy's goal (false: +nohandover)
  polar_planning: astar      # beyond-polar: A* to the polar goal; direct: the goal to the local planner (+direct)
  deterministic: true        # BEyond: the Gaussian's mean; false samples it, seeded per episode (+sample)
  stall_steps: 40            # BEyond: navigation steps within 0.75 m of one spot after which the
                             #   stall_goal leads for 20 steps; 0 = off
  stall_goal: frontier       # BEyond: frontier (the nearest frontier by path) or policy (its goal kept)
  last_step_stop: false      # frontier, BEyond: STOP on the last step if a mapped target (any cell
                             #   labelled with it) is within reach
