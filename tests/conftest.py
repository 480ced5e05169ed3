"""Shared pytest configuration.

The SDL drivers are set before anything can import pygame (the ``human`` render mode
imports it lazily), so no test ever opens a window or an audio device.
"""

from __future__ import annotations

import os

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import telesurg_env  # noqa: E402, F401  (registers the environments)


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator for test-side randomness (action sequences...)."""
    return np.random.default_rng(12345)
