# RL Zoo hyperparameters for PPO on the vservo benchmark (rl_zoo3 runs this file unchanged):
# Benchmark v1 (0.6.0) counts a success only when parked; these blocks keep the v0 recipe of baselines/configs/ppo_motion.yml
# on the v1 ids: it learns to reach the goal, not to stop there. The parking recipe (fine-tuning with the action
# dead band, baselines/configs/ppo_park_ft.yml) needs baselines.train's init_from, which RL Zoo has no key for.
#
#   python -m rl_zoo3.train --algo ppo --env vservo/ParkingBenchmark-v1 --gym-packages vservo_gym \
#       --conf-file vservo_gym/rl/zoo_hyperparams/ppo.yml
#
# The hyperparameters of baselines/configs/ppo_motion.yml (the best project config) in standard
# RL Zoo keys only; the project's extra keys become:
#   obs_log_diff / motion_obs / command_obs -> env_wrapper vservo_gym.rl.zoo_compat.ZooObsWrapper
#       (the dict observation as the agent's flat Box, vservo_gym.rl.obs.ObsSpec; so normalize works)
#   policy: MirrorPolicy -> policy: vservo_gym.rl.sb3.MirrorPolicy (its mirror_sign comes from the
#       wrapper's observation space)
#   curriculum -> callback vservo_gym.rl.zoo_compat.ToleranceCurriculum (training env only)
#   env_kwargs -> the registered benchmark ids, which need none (vservo_gym/envs/benchmark.py)
# Not expressible: native_vec_env (RL Zoo always builds DummyVecEnv/SubprocVecEnv of single envs,
# slower than baselines.train's native vector env), reward_shaping, domain_randomization,
# log_std_min, and baselines.train's held-out validation seeds and checkpoint selection.
# One block per benchmark id (YAML merge keys); vservo/Parking-v1 gets the benchmark's env kwargs.
vservo/ParkingBenchmark-v1: &ppo
  n_timesteps: 3000000
  policy: vservo_gym.rl.sb3.MirrorPolicy  # mirror-equivariant actor-critic
  n_envs: 64
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.995)"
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

vservo/ParkingBenchmark-Noise2px-v1: *ppo
vservo/ParkingBenchmark-Dropout-v1: *ppo
vservo/ParkingBenchmark-NarrowFOV-v1: *ppo
vservo/Parking-v1:
  <<: *ppo
  env_kwargs:
    scene: random
    n_features: 4
    noise_px: 0.3
    dropout: 0.0
