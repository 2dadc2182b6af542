# beyond train-policy: the BEyond global policy, PPO on the paper's reward (SPEC.md section 5).
# Every key can be overridden on the command line: --set train.total_frames=20000
train:
  decoding: cartesian        # or polar (--decoding)
  total_frames: 40000        # global decisions, summed over the ranks
  num_envs: 4                # per rank
  rollout_steps: 32
  sync_frac: 0.6
  width: 160                 # training frames; the agent's 640x480 in evaluation
  height: 120
  train_scenes: 100
  episodes_per_scene: 10
  val_first_scene: 0         # selection on val scenes 0-9; headline figures on val 20+
  val_scenes: 10
  val_episodes: 20
  eval_every: 25
  checkpoint_every: 5
  seed: 0
  bc_frames: 0
  bc_lr: 0.001
  teacher: frontier          # behaviour cloning's: frontier (the prior) or oracle (the frontier nearest the goal, ground truth)
  decision_interval: 1       # simulator steps per decision in training (the paper's every step)
  target_handover: true
  local_planner: learned     # or greedy
  polar_planning: astar      # polar goals: A* to them; direct: handed to the local planner (the paper)
  agreement_reward: 0.001    # the paper's; 0 for the ablation
  ppo:
    lr: 0.00025
    epochs: 4
    minibatches: 2
    clip: 0.2
    value_clip: 0.2
    value_coef: 0.5
    entropy_coef: 0.001
    max_grad_norm: 0.5
    gamma: 0.99
    gae_lambda: 0.95
    normalize_advantages: true
    lr_decay: linear
  net:
    decoding: cartesian      # follows train.decoding
    crop: 256
    pool: 4
    conv_widths: [32, 64, 64]
    features: 256
    target_embedding: 32
    hidden_size: 256
    recurrent: true
    init_log_std: -1.0
    head: spatial            # linear: the mean from the core; spatial: the expected cell of a softmax over the map features
    spatial_scale: 40.0      # spatial head: logits over the 64x64 input cells, this x (learned + frontier_prior on frontier cells
    frontier_prior: 4.0      #   - radius_prior x the path distance from the agent in half input sides):
    radius_prior: 1.0        #   the policy starts at "the nearest frontier by path"
