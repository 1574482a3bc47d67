# PPO hyperparameters in rl-baselines3-zoo's layout, keyed by env id: also usable as
#   python -m rl_zoo3.train --gym-packages apam_gym.integrations.zoo --algo ppo --env <id> --conf-file configs/ppo/apam_gym.yml
# n_envs trusses of the native vector env; a rollout of n_envs * n_steps = 2048 steps.
#
# Three choices make the default task learnable within 1M steps (agents/ppo.py's docstring):
# - a pressure-rate layer (apam_gym.integrations.sb3.PressureRateVecEnv, the zoo's vec_env_wrapper
#   key): each step the policy moves a held command, both chambers of an APAM together
#   (rate, Pa per step) or its gap p_out - p_in by a factor (gap_rate, the gap's logarithm
#   per step), and observes it. A zero action holds the command, which starts at the
#   standing one; at a given length the axial stiffness is proportional to the gap, and a load nearly across
#   the single APAM's guide asks for a gap of a few Pa;
# - gamma 0.9: a new random load every 0.5 s makes the future beyond the current one noise;
# - env_kwargs (the training env only; evaluation keeps the task's own reward): a
#   stiffness weight of 3 instead of 0.5, so that a truss held too stiff (the easy way
#   to resist the loads) costs as much as a few millimetres of apex error.
apam_gym/Triangle-v0: &defaults
  n_envs: 64
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 32
  batch_size: 512
  n_epochs: 10
  gamma: 0.9
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
  env_kwargs: {stiffness_weight: 3.0}
  vec_env_wrapper:
    - apam_gym.integrations.sb3.PressureRateVecEnv: {rate: 1000.0, gap_rate: 0.5}

apam_gym/Single-v0:
  <<: *defaults

apam_gym/Tripod-v0:
  <<: *defaults

# the bending device: absolute actions (its three commands: the pressure-rate layer is the
# trusses' APAM pairs'), the task's own reward; the shipped model is the checkpoint at
# 600,000 steps of `python -m agents.ppo --env apam_gym/Bender-v0` (agents/models/Bender-v0)
apam_gym/Bender-v0:
  n_envs: 32
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 64
  batch_size: 512
  n_epochs: 10
  gamma: 0.95
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
