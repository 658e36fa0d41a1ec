# PPO on the default benchmark setting (random scenes, 4 features, 0.3 px, no dropout).
# RL Zoo format: env id -> hyperparameters.  See baselines/train.py for our extra keys.
vservo/Parking-v0:  # benchmark v0 (success = reached): the recipe of the shipped v0 agent
  n_timesteps: 15000000
  policy: MirrorPolicy  # mirror-equivariant actor-critic (vservo_gym.rl.sb3.MirrorPolicy)
  n_envs: 64
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.995)"
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.995
  gae_lambda: 0.98
  learning_rate: 3.0e-4
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-0.5)"
  obs_log_diff: 0.01
  env_kwargs:
    scene: random
    n_features: 4
    noise_px: 0.3
    dropout: 0.0
  # tolerance curriculum on the training env only (evaluation: default 5 cm / 2 deg)
  curriculum:
    - [0.0, {position_tol: 0.30, heading_tol: 0.26}]
    - [0.15, {position_tol: 0.20, heading_tol: 0.14}]
    - [0.30, {position_tol: 0.12, heading_tol: 0.087}]
    - [0.50, {position_tol: 0.08, heading_tol: 0.052}]
    - [0.70, {position_tol: 0.05, heading_tol: 0.0349}]
