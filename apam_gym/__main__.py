"""``python -m apam_gym``: run one seeded episode of a scene under a model-based controller.

The controller inverts the model at the target (inverse statics): member lengths from
the target geometry, the member tensions that balance the apex weight and load, a
member stiffness, and ``Apam.pressures_for`` for the chamber pressures. It needs every
APAM to join the apex to a grounded node (the single, triangle and tripod scenes). The
command prints a table of the episode and writes the last frame as a PNG.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np

from apam_gym.env import ApamEnv

MEMBER_STIFFNESS = 400.0  # N/m asked of every member


def inverse_statics_action(env: ApamEnv, target: np.ndarray, load: np.ndarray) -> np.ndarray:
    """The action whose steady pressures hold the apex at ``target`` (Box-clipped)."""
    scene = env.scene
    apex = scene.apex
    bases = []
    for member in scene.apams:
        a, b = member.nodes
        base = a if b == apex else b
        if {a, b} != {apex, base} or not scene.nodes[base].fixed:
            raise ValueError(f"scene {scene.name!r}: the inverse-statics controller needs every "
                             "APAM to join the apex to a grounded node")
        bases.append(np.array(scene.nodes[base].position))
    guide = scene.nodes[apex].guide
    if guide is not None:  # the apex can only sit on its guide
        start = np.array(scene.nodes[apex].position)
        target = start + np.dot(target - start, guide) * np.array(guide)
    units = np.array([(target - base) / np.linalg.norm(target - base) for base in bases])
    lengths = np.array([np.linalg.norm(target - base) for base in bases])
    gravity = np.zeros(2) if scene.gravity is None else np.array(scene.gravity)
    external = scene.nodes[apex].mass * gravity + load
    # Force balance at the apex: sum_i -T_i n_i + external = 0 (least norm if redundant).
    rows = units.T
    if guide is not None:
        rows = np.array([guide]) @ rows
        external = np.array([np.dot(guide, external)])
    tensions = np.linalg.lstsq(rows, external, rcond=None)[0]
    command = np.empty((len(bases), 2))
    for i, (apam, length, tension) in enumerate(zip(scene.apam_models, lengths, tensions,
                                                    strict=True)):
        length = min(length, 0.999 * apam.max_length)
        command[i] = apam.pressures_for(length, tension, MEMBER_STIFFNESS)
    return env.pneumatics.action_from_command(env.pneumatics.clip(command))


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m apam_gym", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="triangle", help="single, triangle or tripod")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--frame", default="episode.png", help="PNG of the last frame ('' for none)")
    args = parser.parse_args(argv)
    env = ApamEnv(args.scene, render_mode="rgb_array" if args.frame else None)
    _, info = env.reset(seed=args.seed)
    print(f"scene {args.scene}, seed {args.seed}: target {1e3 * info['target']} mm")
    print("| step | apex x (mm) | apex y (mm) | error (mm) | apex stiffness (N/m) | substeps |")
    print("|---:|---:|---:|---:|---:|---:|")
    errors, started = [], time.perf_counter()
    for step in range(1, args.steps + 1):
        action = inverse_statics_action(env, info["target"], info["load"])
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

        plt.imsave(args.frame, env.render())
        print(f"last frame written to {args.frame}")
    env.close()


if __name__ == "__main__":
    main()
