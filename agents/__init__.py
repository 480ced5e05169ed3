"""Learned controllers: stable-baselines3 training, the residual policy, trained agents."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["trained_dir"]


def trained_dir() -> Path:
    """The folder of the committed trained agents, ``agents/trained`` (package data).

    Found through :mod:`importlib.resources`, so it is the same from a source checkout,
    an editable install and a wheel.

    Raises
    ------
    RuntimeError
        If the package is not installed as files on disk (e.g. imported from a zip):
        stable-baselines3 loads agents from files.
    """
    root = resources.files(__name__) / "trained"
    if not isinstance(root, Path):
        raise RuntimeError(
            f"the trained agents are at {root}, not in a folder on disk: install telesurg "
            "unzipped (pip install) to use them"
        )
    return root
