"""Test ordering: the soak tests (``@pytest.mark.slow``) are collected first.

Under pytest-xdist (``python -m pytest -n auto``, the README's and CI's command) the
first tests go out to the workers in turn, so the minutes-long soaks start at once on
different workers and the many short tests fill in around them, instead of one soak
being left to run alone at the end.
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable
