# RL Zoo hyperparameters for SAC on the vservo benchmark (rl_zoo3 runs this file unchanged):
# Benchmark v1 (0.6.0) counts a success only when parked; these blocks keep the v0 recipe of baselines/configs/sac_motion.yml
# on the v1 ids: it learns to reach the goal, not to stop there. The parking recipe (fine-tuning with the action
# dead band, baselines/configs/ppo_park_ft.yml) needs baselines.train's init_from, which RL Zoo has no key for.
#
#   python -m rl_zoo3.train --algo sac --env vservo/ParkingBenchmark-v1 --gym-packages vservo_gym \
#       --conf-file vservo_gym/rl/zoo_hyperparams/sac.yml
#
# The hyperparameters of baselines/configs/sac_motion.yml in standard RL Zoo keys only:
#   obs_log_diff / motion_obs -> env_wrapper vservo_gym.rl.zoo_compat.ZooObsWrapper (flat Box obs)
#   curriculum -> callback vservo_gym.rl.zoo_compat.ToleranceCurriculum (training env only)
#   env_kwargs -> the registered benchmark ids, which need none
# policy: MlpPolicy (MirrorPolicy is an on-policy actor-critic: PPO/A2C only).
# One block per benchmark id (YAML merge keys); vservo/Parking-v1 gets the benchmark's env kwargs.
vservo/ParkingBenchmark-v1: &sac
  n_timesteps: 600000
  policy: MlpPolicy
  n_envs: 8
  normalize: "dict(norm_obs=True, norm_reward=False)"
  env_wrapper:
    - vservo_gym.rl.zoo_compat.ZooObsWrapper:
        command: true
        log_diff: 0.01
        motion: true
  callback:
    - vservo_gym.rl.zoo_compat.ToleranceCurriculum:
        stages:
          - [0.0, {position_tol: 0.30, heading_tol: 0.26}]
          - [0.15, {position_tol: 0.20, heading_tol: 0.14}]
          - [0.30, {position_tol: 0.12, heading_tol: 0.087}]
          - [0.50, {position_tol: 0.08, heading_tol: 0.052}]
          - [0.70, {position_tol: 0.05, heading_tol: 0.0349}]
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

vservo/ParkingBenchmark-Noise2px-v1: *sac
vservo/ParkingBenchmark-Dropout-v1: *sac
vservo/ParkingBenchmark-NarrowFOV-v1: *sac
vservo/Parking-v1:
  <<: *sac
  env_kwargs:
    scene: random
    n_features: 4
    noise_px: 0.3
    dropout: 0.0
