"""Test ordering: the soak tests (``@pytest.mark.slow``) are collected first.

Under pytest-xdist (``python -m pytest -n auto``, the README's and CI's command, with
``--maxschedchunk=1`` from pyproject.toml) each worker first gets two tests and then one
at a time as it finishes, so the minutes-long soaks start at once, on different workers,
and the many short tests fill in around them: no soak is left to run alone at the end,
and no worker gets a batch of them.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

# The repository's top-level baselines (agents/, not in the wheel) import from a checkout,
# in every pytest-xdist worker too.
_REPO = str(Path(__file__).resolve().parents[1])
if _REPO not in sys.path:
    sys.path.insert(0, _REPO)

# tests/rllib needs the rllib extra, whose ray[rllib] pins gymnasium 1.2.2: .ci/run runs it
# in an environment of its own (python -m pytest tests/rllib); where ray is not installed
# (the main suite's environment, on the newest gymnasium) it is left out of collection.
collect_ignore = [] if importlib.util.find_spec("ray") is not None else ["rllib"]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable
