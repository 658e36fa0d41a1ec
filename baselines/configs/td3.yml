# TD3 on the default benchmark setting (random scenes, 4 features, 0.3 px, no dropout).
vservo/Parking-v0:  # benchmark v0 (success = reached): the recipe of the shipped v0 agent
  n_timesteps: 300000
  policy: MlpPolicy
  n_envs: 8
  normalize: "dict(norm_obs=True, norm_reward=False)"
  learning_rate: 1.0e-3
  buffer_size: 300000
  batch_size: 256
  learning_starts: 5000
  gamma: 0.99
  train_freq: 8
  gradient_steps: 2
  action_noise: normal_0.1
  policy_kwargs: "dict(net_arch=[128, 128])"
  env_kwargs:
    scene: random
    n_features: 4
    noise_px: 0.3
    dropout: 0.0
