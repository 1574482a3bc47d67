# RLlib PPO (new API stack) on the native vector env, keyed by env id:
#   python -m agents.rllib_ppo --env apam_gym/Triangle-v0 --conf-file configs/rllib/ppo.yml
# the same script on a cluster, unchanged but for the address (docs/scaling.md):
#   python -m agents.rllib_ppo --env apam_gym/Triangle-v0 --address auto
# env_runners: RLlib's env runners (processes) and each one's trusses, one native vector
# env per runner (apam_gym.integrations.rllib); training: PPOConfig.training's keywords;
# model: DefaultModelConfig's; env_kwargs: gym.make kwargs of the training env. The
# hyperparameters are configs/ppo/apam_gym.yml's (SB3) in RLlib's names, without its
# pressure-rate layer (an SB3 VecEnv wrapper): a starting point, not a tuned baseline.
apam_gym/Triangle-v0: &defaults
  env_runners: {num_env_runners: 2, num_envs_per_env_runner: 32}
  training:
    gamma: 0.9
    lambda_: 0.95
    lr: !!float 3e-4
    clip_param: 0.2
    num_epochs: 10
    minibatch_size: 512
    train_batch_size_per_learner: 2048
  model: {fcnet_hiddens: [128, 128]}
  env_kwargs: {stiffness_weight: 3.0}

apam_gym/Single-v0:
  <<: *defaults

apam_gym/Tripod-v0:
  <<: *defaults

apam_gym/Tower-v0:
  <<: *defaults
