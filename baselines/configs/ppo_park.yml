# PPO with the motion inputs that parks (benchmark v1: inside 5 cm / 2 deg and stopped, |v| <= 2 cm/s and
# |w| <= 2 deg/s, for 1 s).  The ppo_motion set-up plus a curriculum on the *stop* as well as on the
# tolerance, on the training env only (validation and test: the strict v1 rule):
#   stage 1: reach a loose tolerance (v0's rule), as ppo_motion learns to;
#   stages 2-5: parked, with the dwell growing 3 -> 10 steps and the stop thresholds shrinking
#   0.3 m/s -> 2 cm/s, so that a stochastic policy can park early in training (its Gaussian noise
#   moves the applied command by up to the acceleration limit, 5 cm/s, per step) and the terminal
#   bonus is seen while the policy's std shrinks.
#   python -m baselines.train --algo ppo --config baselines/configs/ppo_park.yml --out runs/ppo_park
vservo/Parking-v1:
  n_timesteps: 3000000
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
  motion_obs: true
  env_kwargs:
    scene: random
    n_features: 4
    noise_px: 0.3
    dropout: 0.0
    success_rule: parked
  curriculum:
    - [0.0, {position_tol: 0.30, heading_tol: 0.26, success_rule: reached}]
    - [0.15, {position_tol: 0.20, heading_tol: 0.14, success_rule: parked, park_steps: 3, stop_speed: 0.3, stop_yaw_rate: 0.6}]
    - [0.30, {position_tol: 0.12, heading_tol: 0.087, park_steps: 5, stop_speed: 0.15, stop_yaw_rate: 0.3}]
    - [0.50, {position_tol: 0.08, heading_tol: 0.052, park_steps: 8, stop_speed: 0.06, stop_yaw_rate: 0.12}]
    - [0.70, {position_tol: 0.05, heading_tol: 0.0349, park_steps: 10, stop_speed: 0.02, stop_yaw_rate: 0.0349}]
