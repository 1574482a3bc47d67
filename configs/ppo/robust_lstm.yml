# Robust PPO with a recurrent policy (issue 31): configs/ppo/robust.yml's triangle entry with
# an LSTM (sb3-contrib's RecurrentPPO, chosen by the policy name MlpLstmPolicy; PPOPolicy
# carries its memory from step to step), 64 units before the actor's layers, the critic
# without one. Not shipped: docs/controllers.md has what it gave against the MLP.
#   python -m agents.ppo --env apam_gym/Triangle-v0 --conf-file configs/ppo/robust_lstm.yml --seed 1 --out runs/Triangle-v0-lstm
#   python -m agents.ppo --env apam_gym/Single-v0 --conf-file configs/ppo/robust_lstm.yml --seed 0 --out runs/Single-v0-lstm
apam_gym/Triangle-v0: &recurrent
  n_envs: 64
  n_timesteps: !!float 2e6
  policy: 'MlpLstmPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 3.0}"
  n_steps: 32
  batch_size: 512
  n_epochs: 10
  gamma: 0.9
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[128, 128], vf=[128, 128]), lstm_hidden_size=64, enable_critic_lstm=False, shared_lstm=False)"
  env_kwargs:
    stiffness_weight: 3.0
    position_weight: 2.0
    randomization: {geometry: [0.75, 1.25], apex_mass: [0.75, 1.25], time_constants: [0.75, 1.25],
                    damping: [0.75, 1.25]}
  vec_env_wrapper:
    - apam_gym.integrations.sb3.PressureRateVecEnv: {rate: 1000.0, gap_rate: 0.5, error_decay: 0.95}

# the single: as robust.yml's, its ranges [0.7, 1.3] and a learning rate decaying to 0
apam_gym/Single-v0:
  <<: *recurrent
  learning_rate: lin_3e-4
  env_kwargs:
    stiffness_weight: 3.0
    position_weight: 2.0
    randomization: {geometry: [0.7, 1.3], apex_mass: [0.7, 1.3], time_constants: [0.7, 1.3], damping: [0.7, 1.3]}
