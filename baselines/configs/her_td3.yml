# HER + TD3 on the goal-conditioned env (flat image observation/goals, sparse image-space
# reward, success = true-pose tolerance).  DummyVecEnv of single envs; no VecNormalize.
# copy_info_dict=True: compute_reward needs info["penalty"] (SB3 passes {} otherwise).
vservo/ParkingGoal-v0:
  n_timesteps: 300000
  policy: MultiInputPolicy
  n_envs: 4
  normalize: false
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(n_sampled_goal=4, goal_selection_strategy='future', copy_info_dict=True)"
  learning_rate: 1.0e-3
  buffer_size: 300000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.98
  tau: 0.05
  train_freq: 4
  gradient_steps: 2
  action_noise: normal_0.1
  policy_kwargs: "dict(net_arch=[256, 256])"
  env_kwargs:
    scene: random
    n_features: 4
    noise_px: 0.3
    dropout: 0.0
    max_episode_steps: 300
