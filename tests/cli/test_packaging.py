"""The wheel: built, installed into a bare folder and run from there, away from the source.

CI runs the README's test command and nothing else, so the wheel check is this test.
Building the wheel (without isolation: no network) and installing it takes a few seconds.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

from agents.config import ALGOS, load_config
from telesurg.leaderboard import available_controllers

ROOT = Path(__file__).resolve().parents[2]
#: What the wheel is not built from (and what would be slow to copy).
IGNORE = shutil.ignore_patterns(
    ".git",
    ".venv",
    "results",
    "build",
    "dist",
    "*.egg-info",
    "__pycache__",
    ".pytest_cache",
    ".ruff_cache",
    "tests",
    "docs",
    "benchmarks",
)
ENV_ID = "TeleSurg/LeadScrew-v0"


def _clean_env(**extra: str) -> dict[str, str]:
    """The environment without any PYTHON* variable (no source tree on the path), pip
    kept offline and quiet."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INDEX="1", PYTHONNOUSERSITE="1")
    env.update(extra)
    return env


def _run(cmd: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def _install_wheel(tmp: Path) -> Path:
    """Build the wheel from a copy of the source (the build writes ``build/`` and
    ``*.egg-info`` where it runs) and install it alone into ``tmp/site``."""
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=IGNORE)
    env = _clean_env()
    pip = [sys.executable, "-m", "pip"]
    done = _run(
        [*pip, "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp / "dist"), "."],
        src,
        env,
    )
    assert done.returncode == 0, done.stderr
    (wheel,) = (tmp / "dist").glob("telesurg-*.whl")
    site = tmp / "site"
    done = _run([*pip, "install", "-q", "--no-deps", "--target", str(site), str(wheel)], tmp, env)
    assert done.returncode == 0, done.stderr
    return site


def _files(root: Path, pattern: str) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in root.glob(pattern) if p.is_file()}


def test_the_wheel_works_without_the_source_tree(tmp_path: Path) -> None:
    site = _install_wheel(tmp_path)
    elsewhere = tmp_path / "elsewhere"  # cwd outside both the source and the install
    elsewhere.mkdir()
    env = _clean_env(PYTHONPATH=str(site))

    # The package data, byte for byte: every config and every committed agent's files.
    assert _files(site / "configs", "*.yml") == _files(ROOT / "configs", "*.yml")
    shipped = _files(site / "agents" / "trained", "*/*")
    assert shipped == _files(ROOT / "agents" / "trained", "*/*")
    assert any(name.endswith("model.zip") for name in shipped)
    ridge = _files(site / "baselines" / "data", "*.json")
    assert ridge == _files(ROOT / "baselines" / "data", "*.json") and ridge
    mlp = _files(site / "baselines" / "data", "*.npz")
    assert mlp == _files(ROOT / "baselines" / "data", "*.npz") and mlp
    done = _run(
        [
            sys.executable,
            "-c",
            "from baselines.ridge import load_predictor as f; print(f(250).fit_.latency_ms); "
            "from baselines.learned_predictor import load_mlp_predictor as g; "
            "print(g(250).fit_.latency_ms)",
        ],
        elsewhere,
        env,
    )
    assert (done.returncode, done.stdout.split()) == (0, ["250.0", "250.0"]), done.stderr

    # Imports come from the install (not the source tree, not an editable finder), and
    # the shipped configs load.
    code = (
        "import sys, agents, configs, telesurg, telesurg_env\n"
        "from agents.config import ALGOS, load_config\n"
        "for m in (agents, configs, telesurg, telesurg_env):\n"
        "    print(m.__file__)\n"
        f"for algo in ALGOS:\n"
        f"    print(algo, load_config(algo, {ENV_ID!r}).n_timesteps)\n"
    )
    done = _run([sys.executable, "-c", code], elsewhere, env)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    for module_file in lines[:4]:
        assert module_file.startswith(str(site)), module_file
    assert lines[4:] == [f"{a} {load_config(a, ENV_ID).n_timesteps}" for a in ALGOS]

    # The console script pip wrote, run as a user would.
    telesurg = [sys.executable, str(site / "bin" / "telesurg")]
    done = _run([*telesurg, "leaderboard", "--list"], elsewhere, env)
    assert done.returncode == 0, done.stderr
    listed = done.stdout.split()
    assert listed == available_controllers()  # the classic ones and every committed agent
    assert any(name.startswith("agent:") for name in listed)
    done = _run([*telesurg, "train", "--help"], elsewhere, env)
    assert done.returncode == 0, done.stderr
    assert "--algo" in done.stdout
    done = _run([*telesurg, "--version"], elsewhere, env)
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert (done.returncode, done.stdout.strip()) == (0, f"telesurg {version}")


#: What each render mode the envs list needs beyond the simulator (pip names).
RENDER_NEEDS = {"rgb_array": (), "human": ("pygame",)}


def test_every_listed_render_mode_works_on_a_plain_install() -> None:
    """Gymnasium's ``check_env`` opens every mode in ``metadata["render_modes"]``: a mode
    whose library is only in an extra made it fail on ``pip install telesurg`` (it raised
    ``DependencyNotInstalled`` for "human" without pygame)."""
    import gymnasium as gym

    import telesurg_env  # noqa: F401

    core = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {d.split(">")[0].split("=")[0].split("<")[0].strip().lower() for d in core}
    for env_id in ("TeleSurg/LeadScrew-v0", "TeleSurg/Arm4DOF-v0"):
        env = gym.make(env_id)
        modes = env.unwrapped.metadata["render_modes"]
        env.close()
        assert set(modes) <= set(RENDER_NEEDS), (env_id, modes)
        for mode in modes:
            assert set(RENDER_NEEDS[mode]) <= names, (env_id, mode, sorted(names))
