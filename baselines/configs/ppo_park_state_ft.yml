# ppo_park fine-tuned with the planner's filtered state estimate as inputs
#   python -m baselines.train --algo ppo --config baselines/configs/ppo_park_state_ft.yml --out runs/ppo_park_state_ft
# Validation parked (100 episodes from 10,000,000): 0.83 at 0.1 M steps, then falling (0.68 at 0.4 M); ppo_park_state.yml (from scratch) does better
vservo/Parking-v1:
  n_timesteps: 1000000
  init_from: baselines/candidates/ppo_park.zip  # the v1 candidate; its inputs extended by the state entries (weights 0 at the start)
  init_log_std: -1.6  # std 0.2: a stochastic action falls in the dead band (both entries) 15 % of the time
  policy: MirrorPolicy  # mirror-equivariant actor-critic (vservo_gym.rl.sb3.MirrorPolicy)
  n_envs: 64
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.995)"
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.995
  gae_lambda: 0.98
  learning_rate: 1.0e-4
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-0.5)"
  obs_log_diff: 0.01
  motion_obs: true
  action_deadband: 0.1
  state_obs: true  # the planner's filtered pose estimate as 8 more inputs (vservo_gym.rl.state.StateTracker)
  env_kwargs:
    scene: random
    n_features: 4
    noise_px: 0.3
    dropout: 0.0
    success_rule: parked
  curriculum:  # training env only: each step inside 3 cm / 1.5 deg and stopped (2 cm/s, 2 deg/s) earns 1; no end at success
    - [0.0, {position_tol: 0.03, heading_tol: 0.0262, park_steps: 1, terminate_on_success: false, success_bonus: 1.0}]
  reward_shaping: {k: 0.5, r0: 0.1}
