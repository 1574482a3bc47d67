# Robust PPO baselines: configs/ppo/apam_gym.yml's hyperparameters, trained on the
# randomised task (issue 31, apam_gym.task.randomization): every truss of the training
# vector env meets its own robot at each reset, each APAM's geometry (R and L0 together),
# the apex mass, both chambers' time constants and the member damping scaled by a factor
# drawn uniformly in [0.75, 1.25]: beyond the +-20 % of apam_gym.evaluate's fixed
# mismatches (the single's and the tripod's ranges below). The evaluation env
# (EvalCallback) is the nominal task. The shipped models are checkpoints of these runs,
# chosen by their worst success over the nominal task, the four fixed mismatches and the
# paper's 7.5 N load (python -m agents.pick_checkpoint: the triangle's over six seeds'
# checkpoints on seeds 0 to 199, the single's on 0 to 39, the tripod's on 0 to 19; each
# model's training.json names its seed and checkpoint; docs/controllers.md has how, and what
# else was tried: larger training loads, a sharper position term, a heavier apex, a
# decaying learning rate, wider ranges, other seeds, a recurrent policy, a larger network).
#   python -m agents.ppo --env apam_gym/Triangle-v0 --conf-file configs/ppo/robust.yml --out agents/models/Triangle-v0-robust
#   python -m agents.ppo --env apam_gym/Single-v0 --conf-file configs/ppo/robust.yml --out agents/models/Single-v0-robust
#   python -m agents.ppo --env apam_gym/Tripod-v0 --conf-file configs/ppo/robust.yml --out agents/models/Tripod-v0-robust

# the tripod: the plain task and layer; its APAMs are built at lengths a membrane below 0.79
# of its own cannot reach (apam_gym.sim.robot_batch refuses a geometry range below that):
# its geometry from 0.8
apam_gym/Tripod-v0: &defaults
  n_envs: 64
  n_timesteps: !!float 2e6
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
  env_kwargs:
    stiffness_weight: 3.0
    randomization: {geometry: [0.8, 1.25], apex_mass: [0.75, 1.25], time_constants: [0.75, 1.25],
                    damping: [0.75, 1.25]}
  vec_env_wrapper:
    - apam_gym.integrations.sb3.PressureRateVecEnv: {rate: 1000.0, gap_rate: 0.5}

# the triangle and the single: the position term twice the task's (training only), the
# error integral in the rate layer (error_decay: a steady position error grows it, a load's
# transient passes) and the observation clipped at 3 standard deviations of training's (the
# paper's 7.5 N load, 2.5 times training's largest, is 7 of them); the triangle's seed 0 at
# 1,549,504 steps, the best worst case of seeds 0 to 5 on 200 episodes a condition: chosen
# over the settings docs/controllers.md lists
apam_gym/Triangle-v0: &integrating
  <<: *defaults
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 3.0}"
  env_kwargs:
    stiffness_weight: 3.0
    position_weight: 2.0
    randomization: {geometry: [0.75, 1.25], apex_mass: [0.75, 1.25], time_constants: [0.75, 1.25],
                    damping: [0.75, 1.25]}
  vec_env_wrapper:
    - apam_gym.integrations.sb3.PressureRateVecEnv: {rate: 1000.0, gap_rate: 0.5, error_decay: 0.95}

# the single: also wider ranges and a learning rate decaying to 0
apam_gym/Single-v0:
  <<: *integrating
  learning_rate: lin_3e-4
  env_kwargs:
    stiffness_weight: 3.0
    position_weight: 2.0
    randomization: {geometry: [0.7, 1.3], apex_mass: [0.7, 1.3], time_constants: [0.7, 1.3], damping: [0.7, 1.3]}
