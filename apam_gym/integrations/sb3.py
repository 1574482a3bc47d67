"""stable-baselines3 adapter of the native vector env (SB3 takes its own ``VecEnv`` class,
not a Gymnasium ``VectorEnv``).

    from apam_gym.integrations.sb3 import make_sb3_vec_env
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = VecNormalize(VecMonitor(make_sb3_vec_env("apam_gym/Triangle-v0", num_envs=64)))
    PPO("MlpPolicy", venv).learn(100_000)

Each truss's episode ends by truncation (the time limit or a numerical failure; the task
has no terminal state): the adapter reports it as SB3 expects, ``done`` with
``info["TimeLimit.truncated"] = True`` and ``info["terminal_observation"]`` the last
observation, so that PPO bootstraps the value of the state it was cut off in. The
vector env runs in ``SAME_STEP`` autoreset mode, as SB3 resets within the step.

rl-baselines3-zoo builds its envs with ``ExperimentManager.default_vec_env_cls``, called
as SB3's ``make_vec_env`` calls a vec env class: with a list of env factories.
``FactoryVecEnv`` takes that call: it builds one env from the first factory to read its
id and kwargs (``env.spec``), then the native vector env of as many trusses as there are
factories, and reports each episode's return and length as SB3's ``Monitor`` does. The
module ``apam_gym.integrations.zoo`` sets the hook when imported, so that

    python -m rl_zoo3.train --gym-packages apam_gym.integrations.zoo --algo ppo --env apam_gym/Triangle-v0

trains on the native vector env.

``PressureRateVecEnv`` (the zoo's ``vec_env_wrapper``) makes a policy's action a rate
of the chamber pressures in the APAM's antagonistic coordinates (``PressureRateCommand``):
the policy moves a command that the wrapper holds, and observes it. A policy of this kind
integrates its action, so it holds a steady state with a zero action, and its two
actions per APAM act mostly on length and on stiffness.
"""

from __future__ import annotations

import math
import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from apam_gym.envs.apam_env import start_pressures
from apam_gym.envs.apam_vector_env import ApamVectorEnv, takes_threads
from apam_gym.envs.observation import TARGET_COLUMNS
from apam_gym.model.pneumatics import Pneumatics

__all__ = ["FactoryVecEnv", "PressureRateCommand", "PressureRateVecEnv", "SB3VecEnv", "make_sb3_vec_env"]

# per-env info keys copied into SB3's per-env info dicts, those an env's info has (a
# truss's: all but the tip's error; the bending device's: the tip's error, no stiffness)
_INFO_KEYS = ("is_success", "apex_error", "tip_error", "apex_stiffness", "numerical_failure")
_TRUSS_KEYS = ("is_success", "apex_error", "apex_stiffness", "numerical_failure")


def _float32(observation: np.ndarray | dict[str, np.ndarray]) -> np.ndarray | dict[str, np.ndarray]:
    """An observation (a flat array, or the goal mode's Dict of arrays) as SB3's float32."""
    if isinstance(observation, dict):
        return {key: np.asarray(value, dtype=np.float32) for key, value in observation.items()}
    return np.asarray(observation, dtype=np.float32)


class SB3VecEnv(VecEnv):
    """An ``ApamVectorEnv`` (in ``SAME_STEP`` autoreset mode) as an SB3 ``VecEnv``."""

    def __init__(self, env: ApamVectorEnv) -> None:
        if env.autoreset_mode is not AutoresetMode.SAME_STEP:
            raise ValueError("SB3VecEnv needs the vector env in AutoresetMode.SAME_STEP (make_sb3_vec_env "
                             f"builds it so), got {env.autoreset_mode}")
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seed = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        observation, _ = self.env.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        return _float32(observation)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        observation, reward, terminated, truncated, info = self.env.step(self._actions)
        done = terminated | truncated
        # per env, the info keys' entries as Python scalars: one tolist per key (indexing
        # numpy arrays env by env cost more than the rest of the adapter) and a dict display
        # per env (dict(zip(keys, values)) took 2.7x as long at 64 envs)
        keys = [key for key in _INFO_KEYS if key in info]
        if keys == list(_TRUSS_KEYS):
            success, error, stiffness, failure = (info[key].tolist() for key in keys)
            infos: list[dict[str, Any]] = [
                {"is_success": s, "apex_error": e, "apex_stiffness": k, "numerical_failure": f}
                for s, e, k, f in zip(success, error, stiffness, failure, strict=True)]
        else:
            columns = [info[key].tolist() for key in keys]
            infos = [dict(zip(keys, values, strict=True)) for values in zip(*columns, strict=True)]
        # what compute_reward reads of a stored transition (HER)
        if getattr(self.env, "observation_mode", "flat") == "goal":
            for entry, smoothness in zip(infos, info["reward_terms"]["smoothness"].tolist(), strict=True):
                entry["reward_terms"] = {"smoothness": smoothness}
        if done.any():
            final = info.get("final_obs")
            final_info = info.get("final_info", {})
            for k in np.flatnonzero(done).tolist():
                infos[k]["TimeLimit.truncated"] = bool(truncated[k] and not terminated[k])
                infos[k]["terminal_observation"] = _float32(final[k])
                for key in keys:
                    if key in final_info:
                        infos[k][key] = final_info[key][k].item()
        return _float32(observation), reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.env, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        return [False] * len(self._get_indices(indices))

    def _get_indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)


class FactoryVecEnv(SB3VecEnv):
    """``SB3VecEnv`` with the signature of an SB3 vec env class, ``cls(env_fns)``: the
    native vector env of the factories' env id and kwargs, one truss per factory, with
    ``info["episode"]`` (return ``r``, length ``l``, time ``t``) at each episode's end."""

    def __init__(self, env_fns: list, **vec_env_kwargs: Any) -> None:
        probe = env_fns[0]()
        spec = probe.spec
        probe.close()
        if spec is None or spec.vector_entry_point is None:
            raise ValueError("FactoryVecEnv needs envs made by gym.make from an id with a vector_entry_point")
        kwargs = dict(spec.kwargs)
        kwargs.pop("render_mode", None)  # the vector env does not render
        kwargs.setdefault("max_episode_steps", spec.max_episode_steps or 200)
        env = gym.make_vec(spec.id, num_envs=len(env_fns), vectorization_mode="vector_entry_point",
                           autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        super().__init__(env)
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, dtype=int)
        self._started = time.perf_counter()

    def step_wait(self):
        observation, reward, done, infos = super().step_wait()
        self._returns += reward
        self._lengths += 1
        for k in np.flatnonzero(done).tolist():
            infos[k]["episode"] = {"r": float(self._returns[k]), "l": int(self._lengths[k]),
                                   "t": round(time.perf_counter() - self._started, 6)}
            self._returns[k] = 0.0
            self._lengths[k] = 0
        return observation, reward, done, infos


def make_sb3_vec_env(env_id: str, num_envs: int, **kwargs: Any) -> SB3VecEnv:
    """``gym.make_vec(env_id, num_envs, autoreset_mode=SAME_STEP, **kwargs)`` for SB3.

    The trusses' vector env on one thread unless ``num_threads`` says otherwise: beside
    torch's own threads (its default, one per core) the env's threads lose. Measured in an
    SB3 PPO run on 2 cores (``python -m apam_gym.reports.bench threads``): the tower's env
    at 64 trusses took 1.6x less time on 2 threads with torch on one, and more with
    torch's default. ``agents.ppo`` sets torch to one thread and asks for the default
    count (``num_threads=None``)."""
    if takes_threads(env_id):
        kwargs.setdefault("num_threads", 1)
    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                       autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    return SB3VecEnv(env)


class PressureRateCommand:
    """The command layer of a rate policy: its action moves a held command.

    Each APAM's action pair ``(a_0, a_1)``, clipped to [-1, 1], moves the command each env
    step in the APAM's antagonistic coordinates:
    - ``a_0`` moves both chambers by ``rate * a_0`` Pa, which keeps the gap ``p_out - p_in``;
    - ``a_1`` scales the gap by ``exp(gap_rate * a_1)`` (the outer chamber moves).

    At a given length the member's axial stiffness is proportional to the gap while
    ``p_out > p_in``, and 0 otherwise (``MemberModel.tension_and_stiffness``). So ``a_1``
    moves the stiffness's logarithm, the scale of the observation's
    ``ln(k_apex / k_goal)``. A logarithm also spans the gaps the task needs, from a few Pa
    to the chamber range: a load nearly across the single APAM's guide asks for an axial
    stiffness under 1 N/m. ``a_0`` acts mostly on length. The gap stays at least
    ``GAP_FLOOR`` (1 Pa), so it can always grow again (a gap the chamber limits closed
    counts as the floor).

    The command stays within the chamber limits. It is held in the env's action units
    ([-1, 1] per chamber, ``Pneumatics.command_from_action``) and starts each episode at
    the env's starting command (``start_pressures``; with ``reset_noise`` the chambers
    start elsewhere, and move toward that command).

    With ``error_decay`` the layer also keeps a leaky integral of the apex's target error,
    the observation's ``(target - apex) / POSITION_SCALE`` row (``TARGET_COLUMNS``):
    ``I_t = error_decay * I_(t-1) + e_t`` from ``I = 0`` before an episode's first
    observation, in units of that row times env steps (at most ``1 / (1 - error_decay)``
    times the row). A policy that sees it can tell a steady error from a transient one:
    a command that a robot unlike the model holds off the target leaves ``I`` growing,
    where a new load's transient passes (the integral term of a PI controller).

    Arguments: ``pneumatics``, the env's; ``rate`` in Pa per env step; ``gap_rate``, the
    largest change of the gap's natural logarithm per env step; ``error_decay``, the
    integral's factor per env step in [0, 1) (None: no integral).
    """

    GAP_FLOOR = 1.0  # Pa

    def __init__(self, pneumatics: Pneumatics, rate: float, gap_rate: float,
                 error_decay: float | None = None) -> None:
        for name, value, high, unit in (("rate", rate, math.inf, "Pa per env step"),
                                        ("gap_rate", gap_rate, 10.0, "per env step")):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 < value <= high):
                raise ValueError(f"{name} must be a number in (0, {high:g}] ({unit}), got {value!r}")
        if error_decay is not None and (isinstance(error_decay, bool) or not isinstance(error_decay, (int, float))
                                        or not 0.0 <= error_decay < 1.0):
            raise ValueError(f"error_decay must be None or a number in [0, 1) (per env step), got {error_decay!r}")
        self.rate, self.gap_rate = float(rate), float(gap_rate)
        self.error_decay = None if error_decay is None else float(error_decay)
        self.pneumatics = pneumatics
        self.n = pneumatics.n
        self.start = pneumatics.action_from_command(start_pressures(pneumatics)).ravel()
        # the entries the layer appends to the env's observation: the command, the integral
        self.size = self.start.size + (0 if error_decay is None else TARGET_COLUMNS.stop - TARGET_COLUMNS.start)

    def observe(self, observation: np.ndarray, command: np.ndarray, integral: np.ndarray | None = None
                ) -> np.ndarray:
        """The policy's observation ``(..., d + size)``, float32: the env's, the command, and
        with ``error_decay`` the error integral (``integrate``'s, of this observation)."""
        if (integral is None) != (self.error_decay is None):
            raise ValueError("observe takes the error integral exactly when the layer has error_decay")
        parts = [observation, command] + ([] if integral is None else [integral])
        return np.concatenate(parts, axis=-1).astype(np.float32)

    def integrate(self, integral: np.ndarray | None, observation: np.ndarray) -> np.ndarray:
        """The error integral ``(..., 2)`` after ``observation`` (the env's), from the one
        before it (None: an episode's first observation)."""
        if self.error_decay is None:
            raise ValueError("integrate needs a layer with error_decay")
        error = np.asarray(observation, dtype=float)[..., TARGET_COLUMNS]
        return error if integral is None else self.error_decay * np.asarray(integral, dtype=float) + error

    def advance(self, command: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The command ``(..., 2 n)`` one env step after ``command`` under ``action``."""
        action = np.asarray(action, dtype=float)
        if action.shape[-1:] != (2 * self.n,):
            raise ValueError(f"action must have 2 n = {2 * self.n} entries per env, got shape {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action!r}")
        pairs = np.clip(action, -1.0, 1.0).reshape(*action.shape[:-1], self.n, 2)
        pascals = self.pneumatics.command_from_action(command)
        inner = pascals[..., 0] + self.rate * pairs[..., 0]
        gap = np.maximum(pascals[..., 1] - pascals[..., 0], self.GAP_FLOOR) * np.exp(self.gap_rate * pairs[..., 1])
        gap = np.maximum(gap, self.GAP_FLOOR)
        return self.pneumatics.action_from_command(np.stack([inner, inner + gap], axis=-1))


class PressureRateVecEnv(VecEnvWrapper):
    """An SB3 vec env of apam_gym whose actions are pressure rates (``PressureRateCommand``).

    The wrapper holds every env's command and steps the env with it. It appends the
    command to the observation (2 n entries in [-1, 1]), and to ``terminal_observation``
    (the command of the episode's last step); with ``error_decay``, the error integral
    after them (2 entries). An env whose episode ends starts again at the starting command
    (and a new integral). Usable as rl-baselines3-zoo's ``vec_env_wrapper``:
    ``{apam_gym.integrations.sb3.PressureRateVecEnv: {rate: 1000.0, gap_rate: 0.5}}``.
    """

    def __init__(self, venv: VecEnv, rate: float, gap_rate: float, error_decay: float | None = None) -> None:
        self.layer = PressureRateCommand(venv.get_attr("pneumatics", indices=[0])[0], rate, gap_rate, error_decay)
        inner = venv.observation_space
        if error_decay is not None and not isinstance(inner, spaces.Box):
            raise ValueError("error_decay needs the flat observation (a Box), not the goal mode's Dict")
        command, integral = self.layer.start.size, self.layer.size - self.layer.start.size
        observation_space = spaces.Box(
            np.concatenate([inner.low, -np.ones(command), np.full(integral, -np.inf)]).astype(np.float32),
            np.concatenate([inner.high, np.ones(command), np.full(integral, np.inf)]).astype(np.float32),
            dtype=np.float32)
        super().__init__(venv, observation_space=observation_space)
        self.commands = np.repeat(self.layer.start[None], venv.num_envs, axis=0)
        self.integrals: np.ndarray | None = None  # (num_envs, 2) with error_decay

    def reset(self) -> np.ndarray:
        observation = self.venv.reset()
        self.commands[:] = self.layer.start
        if self.layer.error_decay is not None:
            self.integrals = self.layer.integrate(None, observation)
        return self.layer.observe(observation, self.commands, self.integrals)

    def step_async(self, actions: np.ndarray) -> None:
        self.commands = self.layer.advance(self.commands, actions)
        self.venv.step_async(self.commands)

    def step_wait(self):
        observation, reward, done, infos = self.venv.step_wait()
        integrating = self.layer.error_decay is not None
        integrals = self.layer.integrate(self.integrals, observation) if integrating else None
        for k in np.flatnonzero(done).tolist():
            terminal = infos[k]["terminal_observation"]
            last = self.layer.integrate(self.integrals[k], terminal) if integrating else None
            infos[k]["terminal_observation"] = self.layer.observe(terminal, self.commands[k], last)
            if integrating:  # the next episode's first observation starts its integral
                integrals[k] = self.layer.integrate(None, observation[k])
            self.commands[k] = self.layer.start
        self.integrals = integrals
        return self.layer.observe(observation, self.commands, integrals), reward, done, infos
