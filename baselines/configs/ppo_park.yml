# PPO with the motion inputs that parks (benchmark v1: inside 5 cm / 2 deg and stopped, |v| <= 2 cm/s and
# |w| <= 2 deg/s, for 1 s).  One run, two phases, by a curriculum on the *training* env only (validation
# and test: the strict v1 rule):
#   reach (0 - 50 % of the budget): ppo_motion's recipe, the tolerance shrinking 30 cm -> 5 cm, the
#     episode ending when inside (v0's rule);
#   settle (50 - 100 %): episodes run to the time limit and every step inside a tighter tolerance
#     (3 cm / 1.5 deg) *and* slow (|v| <= 6 cm/s, |w| <= 12 deg/s, just above what one step of the
#     acceleration limits moves a stopped command) earns success_bonus = 1: the agent is paid for
#     staying parked.  A stochastic policy cannot meet v1's 2 cm/s for 1 s (its noise moves the
#     command by the acceleration limit, 5 cm/s, each step), so the strict stop is left to
#   the action dead band (ObsSpec.deadband = 0.1): a deterministic action within 0.1 of zero
#     commands exactly zero, and the settle phase drives the mean there.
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
  action_deadband: 0.1  # |action| < 0.1 commands exactly 0: the deterministic policy can stop (ObsSpec.deadband)
  env_kwargs:
    scene: random
    n_features: 4
    noise_px: 0.3
    dropout: 0.0
    success_rule: parked
  curriculum:
    - [0.0, {position_tol: 0.30, heading_tol: 0.26, success_rule: reached}]
    - [0.10, {position_tol: 0.20, heading_tol: 0.14}]
    - [0.20, {position_tol: 0.12, heading_tol: 0.087}]
    - [0.30, {position_tol: 0.08, heading_tol: 0.052}]
    - [0.40, {position_tol: 0.05, heading_tol: 0.0349}]
    - [0.50, {position_tol: 0.03, heading_tol: 0.0262, success_rule: parked, park_steps: 1, stop_speed: 0.06, stop_yaw_rate: 0.21,
              terminate_on_success: false, success_bonus: 1.0}]
