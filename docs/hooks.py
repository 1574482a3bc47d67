"""mkdocs hook: the pages generated at build time (declared in mkdocs.yml's ``hooks``).

- ``envs/<scene>.md``, one per registered id, as Gymnasium's docs render theirs: the
  id's frame, a table of its facts (the spaces of ``gym.make(id)``, the registration, its
  scene's nodes and APAMs) and ``ApamEnv``'s docstring, whose ``##`` sections are the
  environment's reference (action and observation spaces, rewards, starting state,
  episode end, arguments, version history).
- ``envs/bender.md``: ``apam_gym/Bender-v0``'s, from ``BenderEnv``'s docstring likewise.
- ``changelog.md``: the repository's ``CHANGELOG.md``.

Nothing is written into docs/: the pages exist only in the build.
"""

from __future__ import annotations

import inspect
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent


def _mm(value: float) -> str:
    return f"{1e3 * value:g} mm"


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def env_page(name: str, scene_name: str) -> str:
    """The Markdown of the id ``apam_gym/<name>-v0``'s page."""
    import gymnasium as gym

    import apam_gym  # noqa: F401  (registers the ids)
    from apam_gym.envs.apam_env import ApamEnv

    env_id = f"apam_gym/{name}-v0"
    spec = gym.spec(env_id)
    env = gym.make(env_id)
    goal_env = gym.make(env_id, observation_mode="goal")
    try:
        scene = env.unwrapped.scene
        action_space, observation_space = env.action_space, env.observation_space
        goal_space = goal_env.observation_space
    finally:
        env.close()
        goal_env.close()

    n_apams = len(scene.apams)
    fixed = [node for node in scene.nodes if node.fixed]
    apex = scene.nodes[scene.apex]
    goals = scene.stiffness_goals
    duration = spec.max_episode_steps * scene.time_step
    lines = [
        f"# {env_id}",
        "",
        f"![{scene_name}](../frames/{scene_name}.png)",
        "",
        scene.description,
        "",
        "| | |",
        "|---|---|",
        f"| Make | `gym.make(\"{env_id}\")`, `gym.make_vec(\"{env_id}\", num_envs=n)` |",
        f"| Action space | `{action_space}`: `[p_in, p_out]` of each of its {_count(n_apams, 'APAM')} |",
        f"| Observation space | `{observation_space}` |",
        f"| Observation space, `observation_mode=\"goal\"` | `{goal_space}` |",
        f"| Episode | {spec.max_episode_steps} steps of {scene.time_step:g} s ({duration:g} s), truncated |",
        f"| Scene | `{scene_name}` (`apam_gym/scenes/{scene_name}.yaml`) |",
        f"| Nodes | {len(scene.nodes)}: {len(fixed)} fixed, {len(scene.nodes) - len(fixed)} free; "
        f"apex `{apex.name}`, {apex.mass:g} kg" + (", on a guide" if apex.guide is not None else "") + " |",
        f"| Members | {_count(n_apams, 'APAM')}, {_count(len(scene.rigid_members), 'rigid member')} |",
        f"| Ground | {'none' if scene.ground is None else f'y = {scene.ground:g} m'} |",
        f"| Gravity | {'off' if scene.gravity is None else f'{scene.gravity} m/s^2'} |",
        "| Default stiffness goal range | "
        + ("TaskConfig's" if goals is None else f"{goals[0]:g} to {goals[1]:g} N/m") + " |",
        f"| Entry points | `{spec.entry_point}`, vector `{spec.vector_entry_point}` |",
        "",
        "(The table is computed from the registration, `gym.make` and the scene when the docs",
        "are built: `docs/hooks.py`.)",
        "",
        "## Scene",
        "",
        "| node | position (m) | mass (kg) | fixed | guide |",
        "|---|---|---:|---|---|",
    ]
    for node in scene.nodes:
        guide = "-" if node.guide is None else f"{node.guide}"
        lines.append(f"| `{node.name}` | {node.position} | {node.mass:g} | {'yes' if node.fixed else 'no'} | "
                     f"{guide} |")
    lines += ["", "| member | nodes | cells | R | L0 per cell | length limits | material | damping (N s/m) |",
              "|---|---|---:|---|---|---|---|---:|"]
    for i, member in enumerate(scene.apams):
        a = member.actuator
        ends = " - ".join(f"`{scene.nodes[k].name}`" for k in member.nodes)
        lines.append(f"| APAM {i} | {ends} | {a.cells} | {_mm(a.radius)} | {_mm(a.membrane_length)} | "
                     f"{_mm(a.min_length)} to {_mm(a.max_length)} | {a.material} | {a.damping:g} |")
    for member in scene.rigid_members:
        ends = " - ".join(f"`{scene.nodes[k].name}`" for k in member.nodes)
        lines.append(f"| rigid | {ends} | | | | | | |")
    lines += ["", inspect.getdoc(ApamEnv), ""]
    return "\n".join(lines)


def bender_page() -> str:
    """The Markdown of ``apam_gym/Bender-v0``'s page, from its registration, ``gym.make`` and
    ``BenderEnv``'s docstring."""
    import gymnasium as gym

    import apam_gym  # noqa: F401  (registers the ids)
    from apam_gym.envs.bender_env import BenderEnv

    env_id = "apam_gym/Bender-v0"
    spec = gym.spec(env_id)
    env = gym.make(env_id)
    try:
        device, config = env.unwrapped.config.device, env.unwrapped.config
        action_space, observation_space = env.action_space, env.observation_space
    finally:
        env.close()
    duration = spec.max_episode_steps * device.time_step
    lines = [
        f"# {env_id}", "", "![the bending device](../frames/bender.png)", "",
        "| | |", "|---|---|",
        f"| Make | `gym.make(\"{env_id}\")`, `gym.make_vec(\"{env_id}\", num_envs=n)` |",
        f"| Action space | `{action_space}`: `[p_in, p_near, p_opposite]` |",
        f"| Observation space | `{observation_space}` |",
        f"| Episode | {spec.max_episode_steps} steps of {device.time_step:g} s ({duration:g} s), truncated |",
        f"| Device | {device.cells} cells, R {_mm(device.radius)}, L0 {_mm(device.membrane_length)} per cell, "
        f"stack {_mm(device.min_cell_length)}; disks {1e3 * device.disk_mass:g} g, tip "
        f"{1e3 * device.tip_mass:g} g more |",
        f"| Gravity | {'off' if device.gravity is None else f'{device.gravity} m/s^2'} |",
        f"| Substeps per step | {env.unwrapped.world.substeps_per_step()} (the device's bound) |",
        f"| Default task | random reachable targets, random tip loads up to {config.task.load_random_max:g} N "
        f"held {config.task.load_hold:g} s, success within {1e3 * config.task.success_distance:g} mm |",
        f"| Entry points | `{spec.entry_point}`, vector `{spec.vector_entry_point}` |",
        "", "(The table is computed from the registration and `gym.make` when the docs are built:",
        "`docs/hooks.py`.)", "", inspect.getdoc(BenderEnv), ""]
    return "\n".join(lines)


def on_files(files, config):
    from apam_gym import ENVIRONMENTS

    for name, (scene_name, _steps) in ENVIRONMENTS.items():
        files.append(File.generated(config, f"envs/{scene_name}.md", content=env_page(name, scene_name)))
    files.append(File.generated(config, "envs/bender.md", content=bender_page()))
    files.append(File.generated(config, "changelog.md", content=(ROOT / "CHANGELOG.md").read_text()))
    return files
