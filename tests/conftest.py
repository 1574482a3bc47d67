"""Test ordering: the soak tests (``@pytest.mark.slow``) are collected first.

Under pytest-xdist (``python -m pytest -n auto``, the README's and CI's command, with
``--maxschedchunk=1`` from pyproject.toml) each worker first gets two tests and then one
at a time as it finishes, so the minutes-long soaks start at once, on different workers,
and the many short tests fill in around them: no soak is left to run alone at the end,
and no worker gets a batch of them.
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable
