# SAC with the paper's motion estimate as 4 extra inputs (vservo_gym.rl.motion.MotionTracker), on the benchmark.
# Off-policy updates dominate the cost on CPU: 4 gradient steps per 64 env steps (8 envs x 8).
vservo/Parking-v0:  # benchmark v0 (success = reached): the recipe of the shipped v0 agent
  n_timesteps: 600000
  policy: MlpPolicy
  n_envs: 8
  normalize: "dict(norm_obs=True, norm_reward=False)"
  learning_rate: 3.0e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 5000
  gamma: 0.99
  tau: 0.01
  train_freq: 8
  gradient_steps: 4
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[128, 128])"
  obs_log_diff: 0.01
  motion_obs: true
  curriculum:
    - [0.0, {position_tol: 0.30, heading_tol: 0.26}]
    - [0.15, {position_tol: 0.20, heading_tol: 0.14}]
    - [0.30, {position_tol: 0.12, heading_tol: 0.087}]
    - [0.50, {position_tol: 0.08, heading_tol: 0.052}]
    - [0.70, {position_tol: 0.05, heading_tol: 0.0349}]
  env_kwargs:
    scene: random
    n_features: 4
    noise_px: 0.3
    dropout: 0.0
