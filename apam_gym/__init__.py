"""apam_gym: Gymnasium environments for compliant truss robots built from APAMs.

Importing the package registers the environments with Gymnasium::

    import gymnasium as gym
    env = gym.make("apam_gym:apam_gym/Triangle-v0")   # imports apam_gym for you
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

# id name -> (scene, max_episode_steps, task defaults); one table, one registration loop.
# Every id's default task is the full task of TaskConfig's defaults (random targets,
# random loads up to 3 N, a random stiffness goal along the load) with the stiffness
# goal range of its scene: inside the apex stiffness the chamber limits allow over the
# whole target disk for every load drawn (``python -m apam_gym.bench feasibility``,
# tests/test_feasibility.py).
ENVIRONMENTS = {
    "Single": ("single", 200, {"stiffness_goal_range": (30.0, 300.0)}),
    "Triangle": ("triangle", 200, {"stiffness_goal_range": (120.0, 260.0)}),
    "Tripod": ("tripod", 200, {"stiffness_goal_range": (100.0, 500.0)}),
    "Tower": ("tower", 200, {"stiffness_goal_range": (8.0, 30.0)}),
}

for _name, (_scene, _steps, _task) in ENVIRONMENTS.items():
    _id = f"apam_gym/{_name}-v0"
    if _id not in registry:  # importing twice (or reloading) must not register twice
        register(id=_id, entry_point="apam_gym.env:make_env", kwargs={"scene": _scene, **_task},
                 max_episode_steps=_steps)
