"""The stress statistics (harness.STATS), reported when each stress module finishes (``-s``)."""

from __future__ import annotations

import math

import pytest

from tests.sim.stress.harness import STATS


@pytest.fixture(scope="module", autouse=True)
def _report_stats(request):
    for worst in STATS.values():  # this module's worst
        worst.value, worst.where = -math.inf, ""
    yield
    capture = request.config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled():
        print(f"\nstress statistics ({request.module.__name__}):")
        for name, worst in STATS.items():
            print(f"  worst {name}: {worst.value:.6g}  ({worst.where})")
