"""The bending device's native vector env: ``gym.make_vec("apam_gym/Bender-v0",
num_envs=N)`` steps N devices in one compiled call per step (``BenderRows``, the single
env's core); it takes the same kwargs as ``gym.make``."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from apam_gym.envs.bender_env import BenderConfig, BenderRows
from apam_gym.model.pneumatics import clamp

__all__ = ["BenderVectorEnv"]


class BenderVectorEnv(VectorEnv):
    """
    ## Description

    ``num_envs`` independent copies of a ``BenderEnv`` (see its docstring for the device,
    the task, the spaces and the rewards), stepped together: every device is a pymunk
    space of its own, and one compiled call steps them all (``apam_gym.sim.bending_world``).
    Per device it has the single env's observation, action, reward terms,
    ``is_success``, targets and loads (drawn from the vector env's seeded generator).

    ## Autoreset

    ``AutoresetMode.NEXT_STEP`` (Gymnasium's default, which Ray RLlib assumes): the step
    after a device's episode ended resets it and returns its first observation, with
    reward 0 and neither terminated nor truncated. ``AutoresetMode.SAME_STEP`` (what SB3's
    adapter asks for): the ending step resets the device at once and returns its first
    observation, the last one in ``info["final_obs"]`` and its info in
    ``info["final_info"]``.

    ## Arguments

    ``num_envs``, ``max_episode_steps`` (200), and every kwarg of
    ``gym.make("apam_gym/Bender-v0")`` but ``render_mode`` (the vector env does not render).
    """

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, max_episode_steps: int = 200,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}")
        autoreset_mode = AutoresetMode(autoreset_mode)
        if autoreset_mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode must be NEXT_STEP or SAME_STEP, got {autoreset_mode!r}")
        self.autoreset_mode = autoreset_mode
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        if kwargs.get("render_mode") is not None:
            raise ValueError("the vector env does not render; render a single env (gym.make)")
        self.config = config = BenderConfig.from_kwargs(**kwargs)
        self.rows = BenderRows(config, num_envs)
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.single_action_space = config.action_space()
        self.single_observation_space = config.observation_space()
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._done = np.zeros(num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if isinstance(seed, list):
            raise ValueError("seed must be an int or None: the devices share one generator")
        super().reset(seed=seed)
        self.rows.seed_randomization(seed, self.np_random)
        for n in range(self.num_envs):
            self.rows.reset_row(n, self.np_random)
        self._done[:] = False
        observations, infos = self.rows.observe(None)
        return observations, _stacked(infos)

    def step(self, actions):
        actions = np.asarray(actions, dtype=float).reshape(self.num_envs, 3)
        rows = self.rows
        rows.step(actions)  # (raises on NaN)
        clipped = clamp(actions, -1.0, 1.0)
        restarting = np.flatnonzero(self._done)
        for n in restarting.tolist():  # NEXT_STEP: the step after an end is the device's reset
            rows.reset_row(n, self.np_random)
        observations, infos = rows.observe(clipped)
        rewards = np.array([sum(info["reward_terms"].values()) for info in infos])
        failed = np.array([info["numerical_failure"] for info in infos])
        truncated = failed | (rows.steps >= self.max_episode_steps)
        kept = np.ones(self.num_envs, dtype=bool)
        kept[restarting] = False
        for n in restarting.tolist():
            rewards[n] = 0.0
            infos[n]["reward_terms"] = {name: 0.0 for name in infos[n]["reward_terms"]}
        truncated &= kept
        rows.previous_actions[kept] = clipped[kept]
        info = _stacked(infos)
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            ended = np.flatnonzero(truncated)
            if ended.size:
                final_observations, final_info = observations, info
                for n in ended.tolist():
                    rows.reset_row(n, self.np_random)
                observations, infos = rows.observe(clipped)
                for n in ended.tolist():  # (a reset's terms are empty)
                    infos[n]["reward_terms"] = final_info["reward_terms"] and {
                        name: 0.0 for name in final_info["reward_terms"]}
                info = _stacked(infos)
                info["final_obs"] = np.array([final_observations[n] if truncated[n] else None
                                              for n in range(self.num_envs)], dtype=object)
                info["_final_obs"] = truncated.copy()
                info["final_info"] = final_info
                info["_final_info"] = truncated.copy()
            truncated_now = truncated
            self._done[:] = False
            return observations, rewards, np.zeros(self.num_envs, dtype=bool), truncated_now, info
        self._done = truncated.copy()
        return observations, rewards, np.zeros(self.num_envs, dtype=bool), truncated, info


def _stacked(infos: list[dict[str, Any]]) -> dict[str, Any]:
    """The rows' infos as Gymnasium's vector info: each key's values stacked, with its
    ``_key`` mask (every row has every key); ``reward_terms`` and ``robot`` dicts of arrays."""
    out: dict[str, Any] = {}
    for key in infos[0]:
        if isinstance(infos[0][key], dict):  # reward_terms, robot
            names = infos[0][key].keys()
            out[key] = {name: np.array([info[key][name] for info in infos]) for name in names}
        else:
            out[key] = np.array([info[key] for info in infos])
        out[f"_{key}"] = np.ones(len(infos), dtype=bool)
    return out
