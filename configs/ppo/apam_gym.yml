# PPO hyperparameters in rl-baselines3-zoo's layout, keyed by env id: also usable as
#   python -m rl_zoo3.train --gym-packages apam_gym.zoo --algo ppo --env <id> --conf-file configs/ppo/apam_gym.yml
# n_envs trusses of the native vector env; a rollout of n_envs * n_steps = 2048 steps.
apam_gym/Single-v0: &defaults
  n_envs: 64
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 32
  batch_size: 512
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[128, 128], vf=[128, 128]))"

apam_gym/Triangle-v0:
  <<: *defaults

apam_gym/Tripod-v0:
  <<: *defaults
