"""apam_gym: Gymnasium environments for compliant truss robots built from APAMs.

Importing the package registers the environments with Gymnasium:

```python
import gymnasium as gym
env = gym.make("apam_gym:apam_gym/Triangle-v0")   # imports apam_gym for you
```
"""

from pathlib import Path

from gymnasium.envs.registration import register, registry

from apam_gym.compiled_cache import clear_stale_caches

__version__ = "0.1.0"

# numba's cached machine code of a function that calls another module's compiled code
# does not notice when that module changes: drop such caches before anything loads them
clear_stale_caches(Path(__file__).parent)

# id name -> (scene, max_episode_steps); one table, one registration loop. Every id's
# default task is the full task of TaskConfig's defaults (random targets, random loads up
# to 3 N, a random stiffness goal along the load) with the stiffness goal range its scene
# declares (``stiffness_goals``): inside the apex stiffness the chamber limits allow on
# a grid over the target disk and the loads drawn (``python -m apam_gym.reports.bench
# feasibility``, tests/task/test_feasibility.py).
ENVIRONMENTS = {
    "Single": ("single", 200),
    "Triangle": ("triangle", 200),
    "Tripod": ("tripod", 200),
    "Tower": ("tower", 200),
}

for _name, (_scene, _steps) in ENVIRONMENTS.items():
    _id = f"apam_gym/{_name}-v0"
    if _id not in registry:  # importing twice (or reloading) must not register twice
        register(id=_id, entry_point="apam_gym.envs.apam_env:make_env", kwargs={"scene": _scene},
                 max_episode_steps=_steps, vector_entry_point="apam_gym.envs.apam_vector_env:make_vector_env")

# the paper's soft bending device (its Fig. 14): one id, its own env and vector env
if "apam_gym/Bender-v0" not in registry:
    register(id="apam_gym/Bender-v0", entry_point="apam_gym.envs.bender_env:BenderEnv", max_episode_steps=200,
             vector_entry_point="apam_gym.envs.bender_vector_env:BenderVectorEnv")
