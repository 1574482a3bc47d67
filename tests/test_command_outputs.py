"""What the commands print and where they write (issue 29): plots and frames under ``runs/``
(git ignores it) unless told otherwise, stdout the tables only, stderr what is running."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

from apam_gym.evaluate import evaluate

ROOT = Path(__file__).resolve().parents[1]


def _files(directory: Path) -> list[str]:
    return sorted(path.relative_to(directory).as_posix() for path in directory.rglob("*") if path.is_file())


def _run(tmp_path: Path, *command: str) -> subprocess.CompletedProcess:
    """``python -m <command>`` in ``tmp_path`` as the current directory, the checkout importable."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, "-m", *command], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=600, check=True)


def test_the_main_job_writes_its_frame_under_runs_and_nothing_else(tmp_path):
    """``python -m apam_gym`` without arguments wrote episode.png into the current directory
    (an untracked file at the repository root); its frame goes to runs/episode.png, the
    directory created."""
    result = _run(tmp_path, "apam_gym")
    assert _files(tmp_path) == ["runs/episode.png"]
    assert (tmp_path / "runs" / "episode.png").stat().st_size > 0
    assert "last frame written to runs/episode.png" in result.stdout


def test_compare_says_what_it_runs_on_stderr_and_prints_only_tables_on_stdout(tmp_path):
    """agents.compare printed nothing until its first table (a minute of numba compiling on
    a fresh install, then the episodes): it announces the warm-up, and a bar per controller
    counts its episodes and names the condition running, on stderr; stdout is the tables;
    the plots go under runs/."""
    result = _run(tmp_path, "agents.compare", "--env", "apam_gym/Single-v0", "--episodes", "2",
                  "--conditions", "nominal,paper load 7.5 N", "--no-true-model", "--no-demonstration")
    err = result.stderr.replace("\r", "\n")
    assert "numba kernels" in err and "kernels ready in" in err
    for controller in ("inverse", "zero action"):
        lines = [line for line in err.splitlines() if line.startswith(f"{controller} on apam_gym/Single-v0")]
        assert any("4/4" in line for line in lines), err
        assert any("nominal" in line for line in lines) and any("paper load 7.5 N" in line for line in lines)
    assert all(line.startswith("|") or line.startswith("Reach") for line in result.stdout.splitlines() if line)
    assert "| inverse on `apam_gym/Single-v0`" in result.stdout
    assert _files(tmp_path) == ["runs/compare_error_vs_compute.png", "runs/compare_trajectories.png"]


def test_compare_quiet_prints_nothing_on_stderr(tmp_path, monkeypatch, capsys):
    from agents.compare import main

    monkeypatch.chdir(tmp_path)
    main(["--env", "apam_gym/Single-v0", "--episodes", "1", "--conditions", "nominal", "--no-true-model",
          "--no-demonstration", "--plots", "", "--quiet"])
    captured = capsys.readouterr()
    assert captured.err == ""
    assert "| zero action on `apam_gym/Single-v0`" in captured.out
    assert _files(tmp_path) == []


def test_evaluate_reports_each_episode_as_it_ends():
    """evaluate's ``progress`` hook gets every record, in the order of the result's."""
    from agents.compare import ZeroAction

    seen = []
    env_id = "apam_gym/Single-v0"
    result = evaluate(ZeroAction(gym.make(env_id)), env_id, seeds=[0, 1],
                      conditions=("nominal", "paper mass 200 g"), progress=seen.append)
    assert seen == list(result.records)
    assert [(r.condition, r.seed) for r in seen] == [("nominal", 0), ("nominal", 1), ("paper mass 200 g", 0),
                                                     ("paper mass 200 g", 1)]


COMMANDS = ("apam_gym", "apam_gym.reports.bench", "apam_gym.reports.membrane_report", "apam_gym.render.renderer",
            "apam_gym.warm_up", "agents.compare", "agents.ppo", "agents.rllib_ppo")


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_answers_help_and_writes_nothing(command, tmp_path):
    """``python -m <command> --help`` prints its usage and writes nothing: the renderer took
    ``--help`` for its output directory (and wrote the frames into ``./--help/``), and
    agents.compare's help failed on a ``%`` in a condition's name."""
    result = _run(tmp_path, command, "--help")
    assert result.stdout.startswith("usage: python -m ")
    assert _files(tmp_path) == []


def test_the_warm_up_steps_each_id_and_says_so(tmp_path):
    """``python -m apam_gym.warm_up`` (a node's or image's one-off compile) prints a line per
    id and writes nothing where it runs."""
    result = _run(tmp_path, "apam_gym.warm_up", "--env", "apam_gym/Triangle-v0", "--env", "apam_gym/Bender-v0")
    lines = result.stdout.splitlines()
    assert [line.split(":")[0] for line in lines[:2]] == ["apam_gym/Triangle-v0", "apam_gym/Bender-v0"]
    assert lines[2].startswith("compiled kernels ready in numba's cache")
    assert _files(tmp_path) == []
