# Fine-tuning of ppo_motion for final precision: episodes do not end at success and each step
# inside a tighter tolerance (3 cm / 1.5 deg) earns success_bonus = 1, so the agent learns to
# stay parked instead of drifting off after arriving.  Resume from ppo_motion's last checkpoint:
#   mkdir -p runs/ppo_motion_settle/checkpoints && cp runs/ppo_motion/checkpoints/model_*2999808* runs/ppo_motion_settle/checkpoints/
#   python -m baselines.train --algo ppo --config baselines/configs/ppo_motion_settle.yml --out runs/ppo_motion_settle --resume
vservo/Parking-v0:  # benchmark v0 (success = reached): the recipe of the shipped v0 agent
  n_timesteps: 4000000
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
    terminate_on_success: false
    success_bonus: 1.0
    position_tol: 0.03
    heading_tol: 0.0262
