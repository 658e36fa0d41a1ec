# ppo_park.yml (reach phase, then the settle phase) with the planner's filtered state estimate as 8 more inputs
# (state_obs: vservo_gym.rl.state.StateTracker, the planner's step 1 on the images and the applied commands; nothing
# privileged).  Validation parked (100 episodes from 10,000,000): 0.73 at the first settle evaluation (1.75 M steps),
# best 0.75 at 2.75 M (ppo_park.yml without the state inputs: best 0.38); results/training/curves.md (ppo_park_state).
# Not a candidate: below ppo_park (0.82 on the same seeds).  3 M steps took 44 min here beside a DAgger run (the
# state estimate costs ~2x the env step).
#   python -m baselines.train --algo ppo --config baselines/configs/ppo_park_state.yml --out runs/ppo_park_state --threads 1 --eval-freq 250000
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
  state_obs: true  # the planner's filtered pose estimate as 8 more inputs (vservo_gym.rl.state.StateTracker)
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
