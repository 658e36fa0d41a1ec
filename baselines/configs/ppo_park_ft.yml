# ppo_motion (v0: 3 M steps, 22 min) fine-tuned to park (benchmark v1), 1 M more steps (2.5 min here):
#   init_from: ppo_motion's weights and observation statistics (baselines/init/, the v0 agent shipped
#     until 0.5.0); init_log_std: its exploration cut to std 0.2, so that a stochastic action falls in
#     the dead band (action_deadband = 0.1: within 0.1 of zero the command is exactly zero) often enough
#     for an exact stop to be tried;
#   the training env (curriculum, training only; validation is v1) runs episodes to the time limit, and
#     each step inside 3 cm / 1.5 deg and stopped (2 cm/s, 2 deg/s) earns success_bonus = 1;
#   reward_shaping: the progress term uses the polar parking potential (baselines.common.parking_potential),
#     which pays for turning towards the goal line to remove a lateral offset.
# The best validation checkpoint (0.82 at 0.75 M steps) is baselines/candidates/ppo_park.zip; it does not
# meet the shipping bar (90 % parked on the benchmark's test seeds), see results/leaderboard/.
#   python -m baselines.train --algo ppo --config baselines/configs/ppo_park_ft.yml --out runs/ppo_park_ft
vservo/Parking-v1:
  n_timesteps: 1000000
  init_from: baselines/init/ppo_motion.zip  # the v0 agent ppo_motion (shipped until 0.5.0), kept as a training input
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
  env_kwargs:
    scene: random
    n_features: 4
    noise_px: 0.3
    dropout: 0.0
    success_rule: parked
  curriculum:  # training env only: each step inside 3 cm / 1.5 deg and stopped (2 cm/s, 2 deg/s) earns 1; no end at success
    - [0.0, {position_tol: 0.03, heading_tol: 0.0262, park_steps: 1, terminate_on_success: false, success_bonus: 1.0}]
  reward_shaping: {k: 0.5, r0: 0.1}
