"""The wheel ships the package with its scenes, and ``gym.make`` works from an installed
copy, in a fresh virtual environment, run outside the repository.

The wheel is built from a copy of the source tree in a temporary directory, so the build
writes no ``build/`` or ``*.egg-info`` into the working tree. No network: pip builds
without isolation (the installed setuptools) and installs with ``--no-deps --no-index``
into a venv that sees the system site-packages (gymnasium, pymunk, numpy, ...).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import site
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCENES = sorted(p.name for p in (REPO / "apam_gym" / "scenes").glob("*.yaml"))


def _run(command: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy", PIP_NO_INPUT="1")
    result = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True,
                            timeout=600, check=False)
    assert result.returncode == 0, f"{command}\n{result.stdout}\n{result.stderr}"
    return result


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    source = tmp_path_factory.mktemp("source") / "apam_gym_src"
    shutil.copytree(REPO, source, symlinks=True, ignore=shutil.ignore_patterns(
        ".*", "build", "dist", "*.egg-info", "__pycache__", "runs", "tests"))
    out = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation",
          "--no-index", "--wheel-dir", str(out)], cwd=source)
    (built,) = out.glob("apam_gym-*.whl")
    return built


def test_scenes_are_package_data_and_configs_links_to_them():
    # (tomllib is Python >= 3.11 and the project supports 3.10: read the one table by hand)
    text = (REPO / "pyproject.toml").read_text(encoding="utf-8")
    table = text.split("[tool.setuptools.package-data]", 1)[1].split("\n[", 1)[0]
    assert re.search(r'^apam_gym\s*=\s*\[[^\]]*"scenes/\*\.yaml"', table, re.MULTILINE)
    link = REPO / "configs" / "scenes"
    assert link.is_symlink() and link.resolve() == (REPO / "apam_gym" / "scenes").resolve()
    assert {"single.yaml", "triangle.yaml", "tripod.yaml", "tower.yaml"} <= set(SCENES)


def test_wheel_contains_the_package_and_every_scene(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        for module in ("__init__", "envs/apam_env", "envs/apam_vector_env", "scene", "task/tracking",
                       "sim/batch_world", "sim/chipmunk/layout", "model/statics", "model/actuator",
                       "model/pneumatics", "render/renderer", "integrations/sb3"):
            assert f"apam_gym/{module}.py" in names
        for scene in SCENES:
            shipped = archive.read(f"apam_gym/scenes/{scene}")
            assert shipped == (REPO / "apam_gym" / "scenes" / scene).read_bytes()
    assert not any(name.startswith(("tests/", "configs/", "agents/")) for name in names)


def test_installed_wheel_makes_every_env_outside_the_repo(wheel, tmp_path):
    environment = tmp_path / "venv"
    venv.create(environment, system_site_packages=True, with_pip=False, symlinks=True)
    python = str(environment / "bin" / "python")
    # The dependencies come from the interpreter running the tests (itself possibly a
    # venv, as in CI, whose packages system_site_packages would not reach). Plain paths in
    # a .pth are appended after the venv's own site-packages and their own .pth files
    # (an editable install of the repo among them) are not processed, so the wheel wins.
    own = subprocess.run([python, "-c", "import site; print(site.getsitepackages()[0])"],
                         capture_output=True, text=True, check=True).stdout.strip()
    Path(own, "test-dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    # the system pip, run by the venv's interpreter, installs into the venv
    _run([python, "-m", "pip", "install", "--no-deps", "--no-index", str(wheel)], cwd=tmp_path)
    script = (
        "import json, math\n"
        "import gymnasium as gym\n"
        "import apam_gym\n"
        "from apam_gym.scene import available_scenes\n"
        "steps = {}\n"
        "for name in apam_gym.ENVIRONMENTS:\n"
        "    env = gym.make(f'apam_gym/{name}-v0')\n"
        "    env.reset(seed=0)\n"
        "    observation, reward, terminated, truncated, info = env.step(env.action_space.sample())\n"
        "    steps[name] = [len(observation), reward, bool(terminated or truncated)]\n"
        "print(json.dumps({'file': apam_gym.__file__,\n"
        "                  'scenes': list(available_scenes('truss')) + list(available_scenes('bending_device')),\n"
        "                  'steps': steps}))\n"
    )
    result = _run([python, "-c", script], cwd=tmp_path)
    report = json.loads(result.stdout.strip().splitlines()[-1])
    installed = Path(report["file"]).resolve()
    assert installed.is_relative_to(environment.resolve())
    assert not installed.is_relative_to(REPO)
    assert sorted(f"{name}.yaml" for name in report["scenes"]) == SCENES
    # the default task (6 + 3 n, the load 2, the stiffness goal 2)
    assert {name: size for name, (size, _, _) in report["steps"].items()} == {
        "Single": 13, "Triangle": 16, "Tripod": 19, "Tower": 25}
    for _, reward, ended in report["steps"].values():
        assert math.isfinite(reward) and reward <= 0 and not ended
