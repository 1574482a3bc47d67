"""The env tests render headless (SDL's dummy drivers), in this process and the ones it starts."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _headless_sdl(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
