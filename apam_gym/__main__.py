"""``python -m apam_gym``: run one seeded episode of a scene under a model-based controller.

The controller inverts the model at the target (``feasibility.inverse_pressures``):
member lengths from the target geometry, the member tensions that balance the apex weight
and load, the member stiffnesses that give the apex its stiffness goal along the load,
and each APAM's pressures for them. (The baseline of ``agents/inverse.py`` adds chamber-lag
compensation and integral feedback to the same inverse.) The command prints a table of
the episode and writes the last frame as a PNG (``runs/episode.png`` by default, under the
current directory; ``--frame PATH`` for elsewhere, ``--frame ''`` for none).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from apam_gym.envs.apam_env import ApamEnv
from apam_gym.task.feasibility import Truss, inverse_pressures
from apam_gym.task.tracking import stiffness_direction


def inverse_action(env: ApamEnv, target: np.ndarray, load: np.ndarray, goal: float | None) -> np.ndarray:
    """The action whose steady pressures hold the apex at ``target`` under ``load`` with
    the apex stiffness ``goal`` along the load (the model inverse,
    ``feasibility.inverse_pressures``; Box-clipped)."""
    truss = Truss.from_scene(env.scene, env.model.members)
    direction = stiffness_direction(load, env.task_config.stiffness_direction)
    found = inverse_pressures(truss, target, load, direction, goal)
    return env.pneumatics.action_from_command(env.pneumatics.clip(found.pressures))


# The last frame's default path: under runs/, which git ignores.
FRAME = "runs/episode.png"


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m apam_gym", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="triangle", help="single, triangle, tripod or tower")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--frame", default=FRAME,
                        help=f"PNG of the last frame, directories created ('' for none; default {FRAME})")
    args = parser.parse_args(argv)
    env = ApamEnv(args.scene, render_mode="rgb_array" if args.frame else None)
    _, info = env.reset(seed=args.seed)
    print(f"scene {args.scene}, seed {args.seed}: target {1e3 * info['target']} mm")
    goal = info.get("stiffness_goal")
    print(f"stiffness goal {goal:.1f} N/m" if goal is not None else "no stiffness goal")
    print("| step | apex x (mm) | apex y (mm) | error (mm) | apex stiffness (N/m) | substeps |")
    print("|---:|---:|---:|---:|---:|---:|")
    errors, started = [], time.perf_counter()
    for step in range(1, args.steps + 1):
        action = inverse_action(env, info["target"], info["load"], info.get("stiffness_goal"))
        _, _, terminated, truncated, info = env.step(action)
        errors.append(info["apex_error"])
        if step % 20 == 0 or step == 1:
            x, y = 1e3 * info["apex_position"]
            print(f"| {step} | {x:.2f} | {y:.2f} | {1e3 * info['apex_error']:.3f} | "
                  f"{info['apex_stiffness']:.0f} | {info['substeps']} |")
        if terminated or truncated:
            break
    elapsed = time.perf_counter() - started
    print(f"\nRMS error {1e3 * np.sqrt(np.mean(np.square(errors))):.3f} mm, final error "
          f"{1e3 * errors[-1]:.3f} mm, {len(errors) / elapsed:.0f} env steps/s")
    if args.frame:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        Path(args.frame).parent.mkdir(parents=True, exist_ok=True)
        plt.imsave(args.frame, env.render())
        print(f"last frame written to {args.frame}")
    env.close()


if __name__ == "__main__":
    main()
