"""The kernels' warm-up (:mod:`telesurg_env.warmup`): each family runs in its own
process and leaves its kernels in numba's cache; bad requests are refused first."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from telesurg_env.warmup import FAMILIES, main, warm


@pytest.mark.slow
def test_a_family_compiled_into_an_empty_cache_is_loaded_by_a_later_process(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The replay family warmed into an empty cache (``NUMBA_CACHE_DIR``, which the
    spawned process inherits; about 12 s of compiling): a later process that replays a
    recording loads the kernel from that cache instead of compiling it. Without the
    warm-up the same probe compiles it (a miss)."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "warm"))
    seconds = warm(("replay",), workers=1)
    assert set(seconds) == {"replay"} and seconds["replay"] > 1.0  # compiled, not loaded
    assert _replay_cache_stats() == ["1", "0"]  # hits, misses
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cold"))
    assert _replay_cache_stats() == ["0", "1"]


def _replay_cache_stats() -> list[str]:
    """The replay kernel's cache hits and misses in a fresh process that replays."""
    probe = (
        "import numpy as np\n"
        "from telesurg_env import plant\n"
        "from telesurg_env.params import paper_axis\n"
        "from telesurg_env.simulator import AxisSimulator\n"
        "AxisSimulator(paper_axis('z'), dt=1e-3).replay(np.ones(50))\n"
        "s = plant.replay.stats\n"
        "print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))\n"
    )
    return subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True
    ).stdout.split()


def test_every_family_is_warmed_and_timed() -> None:
    """On the cache the test run's own warm-up left, each family loads in seconds."""
    seconds = warm()
    assert set(seconds) == set(FAMILIES)
    assert all(0.0 <= s < 60.0 for s in seconds.values())


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"families": ("everything",)}, r"unknown kernel families \['everything'\]"),
        ({"families": ("replay",), "workers": 0}, r"workers must be an integer >= 1, got 0"),
    ],
)
def test_bad_requests_are_refused_before_any_process_starts(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        warm(**kwargs)


def test_the_command_line_names_every_family(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as ended:
        main(["--help"])
    assert ended.value.code == 0
    out = capsys.readouterr().out
    assert all(name in out for name in FAMILIES)
    with pytest.raises(SystemExit) as ended:
        main(["--workers", "0"])
    assert ended.value.code == 2
    assert "workers must be an integer >= 1" in capsys.readouterr().err


def test_the_top_layer_adds_the_identifications_kernels(capsys: pytest.CaptureFixture[str]) -> None:
    """``python -m telesurg.warmup`` warms the plant's families and the identification's
    (its loop law and regression kernels, which a new user's first diagnosis compiled:
    20 s against 6-10 s), each timed, and its --help names every one."""
    from telesurg import warmup as top

    assert set(top.FAMILIES) == {*FAMILIES, "identification"}
    seconds = top.warm()
    assert set(seconds) == set(top.FAMILIES)
    assert all(0.0 <= s < 60.0 for s in seconds.values())
    with pytest.raises(SystemExit) as ended:
        top.main(["--help"])
    assert ended.value.code == 0
    out = capsys.readouterr().out
    assert all(name in out for name in top.FAMILIES) and "python -m telesurg.warmup" in out
    with pytest.raises(ValueError, match=r"unknown kernel families \['identification'\]"):
        warm(("identification",))  # not a plant family: the plant layer knows none above


@pytest.mark.slow
def test_the_identification_family_leaves_the_loop_law_in_the_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Warmed into an empty cache, the loop law (``baselines.pi.pi_law``) is loaded by a
    later process, not compiled."""
    from telesurg import warmup as top

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "warm"))
    top.warm(("identification",), workers=1)
    probe = (
        "import numpy as np\n"
        "from baselines.pi import pi_law\n"
        "e = np.zeros(10); m = np.zeros(10, dtype=np.bool_)\n"
        "pi_law(e, m, 1e-3, 1.0, 1.0, 13.8, 13.8, 0.0)\n"
        "s = pi_law.stats\n"
        "print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True
    ).stdout.split()
    assert out == ["1", "0"]
