"""Can a controller tell which robot it is on? ``python -m agents.robot_estimate``.

The inverse controller knows the nominal model. On a drawn robot (``randomization=``) the
statics of a settled state carry the robot's geometry factor s and apex mass m: at rest
the apex balances its members' tensions, its weight and the observed load,

    sum_i s^2 T0_i(L_i / s, p_i) u_i + m g + F = 0,

with every length L_i and direction u_i from the observed apex and the scene's fixed
nodes, the pressures p_i and the load F observed, T0 the nominal member model
(``MemberModel.scaled``: the tension of scale s). Two equations at a free apex (the
triangle, the tripod) for the two unknowns: ``estimate`` solves them (least squares,
``scipy.optimize.least_squares``). A guided apex (the single) gives one equation, along
its guide: s and m are not separable from one settled state.

The command runs the nominal inverse controller on seeded episodes of drawn robots
(every factor in [0.8, 1.2]) under a constant observed load (a settled state needs a held
load), estimates (s, m) from the mean of the last ``AVERAGED_STEPS`` observations of each
(1 s, the apex held) and prints the errors against the drawn factors (``info["robot"]``),
without and with the evaluation's sensor noise. What knowing them would buy is the
comparison's "inverse, true model" rows on the randomised condition
(``python -m agents.compare``).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from scipy.optimize import least_squares

import apam_gym  # noqa: F401  (registers the ids)
from agents.inverse import InverseController
from apam_gym.envs.config import EnvModel
from apam_gym.envs.observation import LOAD_SCALE, POSITION_SCALE, VELOCITY_SCALE

__all__ = ["balance_residual", "estimate", "main"]

RANGES = {"geometry": (0.8, 1.2), "apex_mass": (0.8, 1.2), "time_constants": (0.8, 1.2), "damping": (0.8, 1.2)}


def _apex_members(model: EnvModel) -> list[tuple[int, np.ndarray]]:
    """(APAM index, its other node's position) of every APAM at the apex, which must be the
    only free node (the statics are the apex's alone)."""
    scene = model.scene
    free = [i for i, node in enumerate(scene.nodes) if not node.fixed]
    if free != [scene.apex] or scene.rigid_members:
        raise ValueError(f"scene {scene.name!r}: the estimate needs the apex as the only free node, on APAMs alone")
    out = []
    for i, member in enumerate(scene.apams):
        other = member.nodes[0] if member.nodes[1] == scene.apex else member.nodes[1]
        out.append((i, np.array(scene.nodes[other].position, dtype=float)))
    return out


def balance_residual(model: EnvModel, apex: np.ndarray, pressures: np.ndarray, load: np.ndarray,
                     geometry: float, apex_mass: float) -> np.ndarray:
    """(2,) the apex's force balance (N) at rest for a robot of ``geometry`` factor and
    ``apex_mass`` (kg): its members' tensions (the nominal models scaled), its weight and
    ``load``; projected onto the apex's guide where it has one."""
    scene = model.scene
    force = np.array(load, dtype=float) + apex_mass * np.array(scene.gravity or (0.0, 0.0))
    for i, other in _apex_members(model):
        towards = other - apex
        length = float(np.hypot(*towards))
        tension = model.members[i].scaled(geometry).tension(length, *pressures[i])
        force = force + tension * towards / length
    guide = scene.nodes[scene.apex].guide
    if guide is not None:
        direction = np.array(guide, dtype=float) / np.hypot(*guide)
        return np.array([force @ direction])
    return force


def estimate(model: EnvModel, apex: np.ndarray, pressures: np.ndarray, load: np.ndarray) -> tuple[float, float, float]:
    """(geometry factor, apex mass (kg), residual (N)) that balance the settled apex."""
    nominal_mass = model.scene.nodes[model.scene.apex].mass

    def residual(x: np.ndarray) -> np.ndarray:
        return balance_residual(model, apex, pressures, load, x[0], x[1] * nominal_mass)

    found = least_squares(residual, x0=[1.0, 1.0], bounds=([0.5, 0.25], [1.5, 4.0]), xtol=1e-12, ftol=1e-12)
    return float(found.x[0]), float(found.x[1] * nominal_mass), float(np.hypot(*found.fun))


def _decode(env: gym.Env, observation: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """apex (m), pressures (n, 2) (Pa), load (N) from a flat observation (``ApamEnv``'s rows)."""
    model = env.unwrapped.model
    n = len(model.scene.apams)
    start = np.array(model.scene.nodes[model.scene.apex].position, dtype=float)
    apex = start + POSITION_SCALE * observation[0:2]
    pressures = model.pneumatics.command_from_action(observation[6:6 + 2 * n])
    load = LOAD_SCALE * observation[6 + 3 * n:8 + 3 * n]
    return apex, pressures, load


# the estimate takes the mean of the episode's last observations (1 s, the state held)
AVERAGED_STEPS = 50
# the evaluation's sensor noise (apam_gym.evaluate's "sensor noise" condition)
NOISE = {"position_noise": 5e-4, "pressure_noise": 100.0}


def estimate_rows(env_id: str, seeds: Sequence[int], load: tuple[float, float] = (0.0, -3.0),
                  noisy: bool = False) -> list[dict]:
    """Per seed: the drawn robot, the estimate from the mean of the episode's last
    ``AVERAGED_STEPS`` observations under the nominal inverse controller (with the sensor
    noise, ``noisy``), the apex speed there (m/s)."""
    env = gym.make(env_id, randomization={**RANGES, **(NOISE if noisy else {})}, load="constant", load_force=load)
    controller = InverseController(gym.make(env_id, load="constant", load_force=load))
    rows = []
    for seed in seeds:
        observation, info = env.reset(seed=seed)
        state, start = None, True
        done, last = False, []
        while not done:
            action, state = controller.predict(observation, state, np.array([start]))
            start = False
            observation, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            last = [*last, observation][-AVERAGED_STEPS:]
        observation = np.mean(last, axis=0)  # (settled: the noise averages out)
        apex, pressures, observed_load = _decode(env, observation)
        geometry, mass, residual = estimate(env.unwrapped.model, apex, pressures, observed_load)
        nominal_mass = env.unwrapped.scene.nodes[env.unwrapped.scene.apex].mass
        rows.append({"seed": seed, "robot": info["robot"], "geometry": geometry, "apex_mass": mass / nominal_mass,
                     "residual": residual, "speed": float(np.hypot(*(VELOCITY_SCALE * observation[2:4])))})
    return rows


def format_estimate_table(env_id: str, runs: dict[str, Sequence[dict]]) -> str:
    """A row per run of ``estimate_rows`` (name -> rows)."""
    lines = [f"| `{env_id}` | episodes | geometry factor error: median, largest | apex mass error: median, largest "
             "| apex speed at the estimate (mm/s, largest) |", "|---|---|---:|---:|---:|"]
    for name, rows in runs.items():
        geometry = np.array([abs(r["geometry"] - r["robot"]["geometry"]) for r in rows])
        mass = np.array([abs(r["apex_mass"] / r["robot"]["apex_mass"] - 1) for r in rows])
        lines.append(f"| {name} | {len(rows)} | {np.median(geometry):.2g}, {geometry.max():.2g} "
                     f"| {100 * np.median(mass):.2g} %, {100 * mass.max():.2g} % "
                     f"| {1e3 * max(r['speed'] for r in rows):.2g} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m agents.robot_estimate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", action="append", help="env id(s) (default: Triangle-v0 and Tripod-v0)")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0)
    args = parser.parse_args(argv)
    for env_id in args.env or ["apam_gym/Triangle-v0", "apam_gym/Tripod-v0"]:
        seeds = range(args.first_seed, args.first_seed + args.episodes)
        runs = {"drawn robots +-20 %": estimate_rows(env_id, seeds),
                "the same, with sensor noise (0.5 mm, 100 Pa)": estimate_rows(env_id, seeds, noisy=True)}
        print(format_estimate_table(env_id, runs), end="\n\n", flush=True)


if __name__ == "__main__":
    main()
