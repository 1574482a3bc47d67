# PPO hyperparameters in rl-baselines3-zoo's layout, keyed by env id: also usable as
#   python -m rl_zoo3.train --gym-packages apam_gym.zoo --algo ppo --env <id> --conf-file configs/ppo/apam_gym.yml
# (from the repository root, so that the callback's module `agents` imports).
# n_envs trusses of the native vector env; a rollout of n_envs * n_steps = 2048 steps.
#
# Two choices make the default task learnable within 1M steps (agents/ppo.py's docstring):
# - callback StartAtRest: a new policy's mean action is the env's starting command, not
#   the zero action that drops the truss onto its ground;
# - env_kwargs (the training env only; evaluation keeps the task's own reward): a
#   stiffness weight of 3 instead of 0.5, so that a truss held too stiff (the easy way
#   to resist the loads) costs as much as a few millimetres of apex error.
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
  env_kwargs: {stiffness_weight: 3.0}
  callback: agents.ppo.StartAtRest

apam_gym/Triangle-v0:
  <<: *defaults

apam_gym/Tripod-v0:
  <<: *defaults
