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
    categories: []
    seed: 0
# The parts of the agents that map (frontier, beyond): beyond eval --perception / --local-planner
# or --set agent.local_planner=learned override them.
agent:
  perception: gt             # gt: the simulator's labels; learned: the shipped segmentation network
  local_planner: default     # default: each agent's own (frontier greedy, beyond learned); greedy; learned
