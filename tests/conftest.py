"""Shared pytest configuration, for the tests of every layer (``tests/env``: the plant,
sensors, links and envs; ``tests/control``: controllers, predictors and training;
``tests/board``: metrics, floors, the leaderboard and the reproduction; ``tests/ident``:
the identification; ``tests/cli``: the command line and the wheel).

The SDL drivers are set before anything can import pygame (the ``human`` render mode
imports it lazily), so no test ever opens a window or an audio device.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"

import numpy as np
import pytest
from hypothesis import settings
from hypothesis.configuration import set_hypothesis_home_dir

import telesurg_env  # noqa: F401  (registers the environments)

# The tests live in one folder per layer (env, control, board, ident, cli); their shared
# helpers (``helpers.py``) beside this file.
sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator for test-side randomness (action sequences...)."""
    return np.random.default_rng(12345)


# Hypothesis: reproducible runs (derandomized), no example database, and its cache
# under tests/ (it writes its own .gitignore there) instead of the project root.
set_hypothesis_home_dir(Path(__file__).resolve().parent / ".hypothesis")
settings.register_profile("telesurg", database=None, derandomize=True, print_blob=True)
settings.load_profile("telesurg")


def pytest_sessionstart(session: pytest.Session) -> None:
    """Before the test workers start (this runs first in the controller: xdist starts
    its workers last), compile the plant's kernels once, a process per kernel family
    side by side (:mod:`telesurg.warmup`: the plant's families and the identification's),
    instead of in every worker one after the other. A cached kernel only loads (about
    1.5 s for all)."""
    config = session.config
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    from telesurg.warmup import warm

    warm()
