"""rl-baselines3-zoo on the native vector env: ``--gym-packages apam_gym.integrations.zoo``.

Importing this module registers the ids (``import apam_gym``) and sets the zoo's vec env
class hook, ``ExperimentManager.default_vec_env_cls``, to ``apam_gym.integrations.sb3.FactoryVecEnv``:
the zoo's ``n_envs`` then become trusses of one ``ApamVectorEnv``.
"""

from rl_zoo3.exp_manager import ExperimentManager

import apam_gym  # noqa: F401  (registers the ids)
from apam_gym.integrations.sb3 import FactoryVecEnv

ExperimentManager.default_vec_env_cls = FactoryVecEnv
