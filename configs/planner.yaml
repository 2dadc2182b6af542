# beyond train-planner: the learned local planner (PointNav on RGB-D) trained with DD-PPO.
# Every key can be overridden on the command line: --set train.total_frames=500000
train:
  total_frames: 2000000      # summed over the ranks
  num_envs: 8                # per rank
  rollout_steps: 64
  sync_frac: 0.6             # DD-PPO straggler pre-emption
  width: 80                  # training frames (the network's input size; the agent's 640x480 are pooled to it)
  height: 60
  regime: local              # local: geodesic 0.5-5 m (what A* hands the planner); standard: 1-30 m; mixed: half each
  train_scenes: 200
  episodes_per_scene: 80
  val_first_scene: 0         # checkpoint selection on val scenes 0-9; headline figures on val 20+
  val_scenes: 10
  val_episodes: 60
  eval_every: 25
  checkpoint_every: 10
  seed: 0
  bc_frames: 0               # DAgger warm start from the greedy oracle over the first bc_frames
  bc_lr: 0.001
  init_weights: ""           # fine-tune from these planner weights ("" = from scratch)
  waypoint_lookahead: 0.0    # > 0: moving goals, the pointgoal reads the point this far along the path
  waypoint_fraction: 1.0     # ... in this fraction of the episodes
  ppo:
    lr: 0.00025
    epochs: 2
    minibatches: 2
    clip: 0.2
    value_clip: 0.2
    value_coef: 0.5
    entropy_coef: 0.01
    max_grad_norm: 0.5
    gamma: 0.99
    gae_lambda: 0.95
    normalize_advantages: true
    lr_decay: linear
  net:
    input_size: [60, 80]
    conv_widths: [32, 64, 32]
    visual_features: 256
    goal_features: 32
    action_embedding: 16
    hidden_size: 256
    max_goal_distance: 10.0
