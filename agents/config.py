"""Hyperparameters from YAML (RL Baselines3 Zoo layout) into typed, validated objects.

A file ``configs/<algo>.yml`` has a ``default:`` block and per-env-id blocks that
override it (``env_kwargs`` and ``policy_kwargs`` are merged key by key). Every key is
checked against the algorithm's allowed keys and their types; unknown keys and values of
the wrong type raise :class:`ConfigError` naming the file, the block and the key. YAML is
read with a safe loader (:class:`YamlLoader`, ``yaml.SafeLoader`` that also reads ``3e-4``
as a float); nothing is ever ``eval``'ed.

The committed files are also valid RL Zoo configs (``python -m rl_zoo3.train --algo ppo
--env TeleSurg/LeadScrew-v0 --gym-packages telesurg_env --conf-file configs/ppo.yml``):

* the Zoo reads only the env-id block, so it repeats ``default`` with the YAML merge key
  (``<<: *default``);
* ``policy_kwargs`` may be the Zoo's string, ``"dict(net_arch=[64, 64],
  activation_fn=nn.Tanh)"``: it is *parsed* here (literals, and ``nn.<Activation>`` from
  a fixed table), never evaluated; a mapping ``{net_arch: ..., activation_fn: tanh}``
  works too (project only);
* the residual policy is the Zoo's ``env_wrapper: [{agents.residual.ResidualWrapper:
  {base: NAME, scale: S}}]`` (the only wrapper this loader accepts); the older
  ``residual`` / ``residual_scale`` keys still load but are not Zoo keys;
* TD3's exploration noise is the Zoo's ``noise_type: normal`` and ``noise_std``
  (``action_noise_sigma`` still loads, project only).
"""

from __future__ import annotations

import ast
import hashlib
import json
import re
from dataclasses import asdict, dataclass, field
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "ALGOS",
    "ConfigError",
    "PolicyKwargs",
    "TrainConfig",
    "YamlLoader",
    "config_hash",
    "load_config",
    "yaml_load",
    "yaml_problem",
]

#: The shipped ``configs/`` folder (package data: the same from a checkout and a wheel).
CONFIG_DIR: Traversable = resources.files("configs")

ALGOS = ("ppo", "sac", "td3", "recurrentppo")
#: The RL Zoo's names of the algorithms whose names differ (sb3-contrib's RecurrentPPO
#: is the Zoo's ``ppo_lstm``).
ZOO_ALGO_NAMES = {"recurrentppo": "ppo_lstm"}

_COMMON: dict[str, type | tuple[type, ...]] = {
    "policy": str,
    "n_timesteps": (int, float),
    "n_envs": int,
    "learning_rate": (int, float),
    "batch_size": int,
    "gamma": (int, float),
    "residual": (str, type(None)),
    "residual_scale": (int, float),
    "env_kwargs": dict,
    "policy_kwargs": (dict, str),
    "env_wrapper": (str, dict, list, type(None)),
}
_ALGO_KEYS: dict[str, dict[str, type | tuple[type, ...]]] = {
    "ppo": {
        "n_steps": int,
        "n_epochs": int,
        "gae_lambda": (int, float),
        "clip_range": (int, float),
        "ent_coef": (int, float),
        "vf_coef": (int, float),
        "max_grad_norm": (int, float),
    },
    "recurrentppo": {
        "n_steps": int,
        "n_epochs": int,
        "gae_lambda": (int, float),
        "clip_range": (int, float),
        "ent_coef": (int, float),
        "vf_coef": (int, float),
        "max_grad_norm": (int, float),
    },
    "sac": {
        "buffer_size": int,
        "learning_starts": int,
        "tau": (int, float),
        "train_freq": int,
        "gradient_steps": int,
        "ent_coef": (str, int, float),
    },
    "td3": {
        "buffer_size": int,
        "learning_starts": int,
        "tau": (int, float),
        "train_freq": int,
        "gradient_steps": int,
        "policy_delay": int,
        "target_policy_noise": (int, float),
        "target_noise_clip": (int, float),
        "action_noise_sigma": (int, float),
        "noise_type": str,
        "noise_std": (int, float),
    },
}
ACTIVATIONS = ("relu", "tanh", "elu", "leaky_relu")
#: The policy_kwargs only a recurrent policy takes.
LSTM_POLICY_KWARGS = ("lstm_hidden_size", "n_lstm_layers")
_NOT_ALGO_KWARGS = (
    "policy",
    "n_timesteps",
    "n_envs",
    "residual",
    "residual_scale",
    "residual_taps",
    "residual_correct",
    "env_kwargs",
    "policy_kwargs",
    "action_noise_sigma",
    "env_wrapper",
    "noise_type",
    "noise_std",
)
#: The Zoo's ``nn.<Class>`` names of the activations (``torch.nn``).
_NN_ACTIVATIONS = {"ReLU": "relu", "Tanh": "tanh", "ELU": "elu", "LeakyReLU": "leaky_relu"}
#: The one env wrapper a config may name (the residual policy).
RESIDUAL_WRAPPER = "agents.residual.ResidualWrapper"
#: What its correction may act on (agents.residual.CORRECTIONS).
RESIDUAL_CORRECTIONS = ("action", "prediction")


class ConfigError(ValueError):
    """A configuration file or value that cannot be used."""


@dataclass(frozen=True)
class PolicyKwargs:
    """Network shape: hidden layer sizes and activation (by name)."""

    net_arch: tuple[int, ...] = (64, 64)
    activation_fn: str = "relu"
    #: RecurrentPPO only (sb3-contrib's ``MlpLstmPolicy``): the LSTM's size and depth.
    lstm_hidden_size: int | None = None
    n_lstm_layers: int | None = None

    def to_sb3(self) -> dict[str, Any]:
        """``policy_kwargs`` for stable-baselines3 (activation name -> torch class)."""
        import torch.nn as nn

        table = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
        out: dict[str, Any] = {
            "net_arch": list(self.net_arch),
            "activation_fn": table[self.activation_fn],
        }
        for key in LSTM_POLICY_KWARGS:
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out

    def as_dict(self) -> dict[str, Any]:
        """Plain data (the LSTM keys only when set)."""
        out: dict[str, Any] = {
            "net_arch": list(self.net_arch),
            "activation_fn": self.activation_fn,
        }
        out.update({k: getattr(self, k) for k in LSTM_POLICY_KWARGS if getattr(self, k)})
        return out


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run except the seed."""

    algo: str
    env_id: str
    policy: str = "MlpPolicy"
    n_timesteps: int = 100_000
    n_envs: int = 1
    residual: str | None = None
    residual_scale: float = 0.3
    #: History taps of the residual agent's feature observation (0: the raw one;
    #: :class:`agents.residual.ResidualCore`).
    residual_taps: int = 0
    #: What the residual corrects: ``"action"`` (voltage) or ``"prediction"`` (position).
    residual_correct: str = "action"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    policy_kwargs: PolicyKwargs = field(default_factory=PolicyKwargs)
    hyperparams: dict[str, Any] = field(default_factory=dict)
    action_noise_sigma: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """Plain-data form (for saving beside a trained agent)."""
        d = asdict(self)
        d["policy_kwargs"] = self.policy_kwargs.as_dict()
        return d


def settings_changed(before: dict[str, Any], now: dict[str, Any]) -> tuple[str, str] | None:
    """How the settings a run or study was made with differ from the ones asked for
    now: ``(was, now)``, each the differing keys as ``key=value`` (sorted), or None if
    they are the same. (A resumed training run and a continued tuning study refuse
    other settings with them.)"""
    differ = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
    if not differ:
        return None
    return (
        ", ".join(f"{k}={before.get(k)!r}" for k in differ),
        ", ".join(f"{k}={now.get(k)!r}" for k in differ),
    )


def config_hash(cfg: TrainConfig) -> str:
    """A short, stable hash of a configuration (for logs and the leaderboard)."""
    blob = json.dumps(cfg.as_dict(), sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


def _check_block(block: Any, where: str, algo: str) -> dict[str, Any]:
    if block is None:
        return {}
    if not isinstance(block, dict):
        raise ConfigError(
            f"{where}: expected a mapping of hyperparameters, got {type(block).__name__}"
        )
    allowed = {**_COMMON, **_ALGO_KEYS[algo]}
    for key, value in block.items():
        if key not in allowed:
            raise ConfigError(
                f"{where}: unknown key {key!r} for {algo}; allowed: {sorted(allowed)}"
            )
        types = allowed[key]
        if isinstance(value, bool) and bool not in (
            types if isinstance(types, tuple) else (types,)
        ):
            raise ConfigError(f"{where}: {key} must be {_names(types)}, got a bool")
        if not isinstance(value, types):
            raise ConfigError(
                f"{where}: {key} must be {_names(types)}, got {type(value).__name__} {value!r}"
            )
    return dict(block)


def _names(types: type | tuple[type, ...]) -> str:
    ts = types if isinstance(types, tuple) else (types,)
    return " or ".join("null" if t is type(None) else t.__name__ for t in ts)


def _parse_policy_kwargs(text: str, where: str) -> dict[str, Any]:
    """The Zoo's ``policy_kwargs`` string (``"dict(net_arch=[64], activation_fn=nn.Tanh)"``
    or a dict literal) as a mapping, by parsing it: literals and ``nn.<Activation>`` only."""

    def value(node: ast.expr) -> Any:
        if (
            isinstance(node, ast.Attribute)
            and node.attr in _NN_ACTIVATIONS
            and ast.unparse(node.value) in ("nn", "th.nn", "torch.nn")
        ):
            return _NN_ACTIVATIONS[node.attr]
        try:
            return ast.literal_eval(node)
        except ValueError:
            raise ConfigError(
                f"{where}: policy_kwargs: cannot use {ast.unparse(node)!r} (literals and "
                f"nn.{'/'.join(_NN_ACTIVATIONS)} only)"
            ) from None

    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except SyntaxError as err:
        raise ConfigError(f"{where}: policy_kwargs {text!r} is not valid: {err.msg}") from None
    if (
        isinstance(tree, ast.Call)
        and isinstance(tree.func, ast.Name)
        and tree.func.id == "dict"
        and not tree.args
        and all(k.arg is not None for k in tree.keywords)
    ):
        return {str(k.arg): value(k.value) for k in tree.keywords}
    if isinstance(tree, ast.Dict) and all(isinstance(k, ast.Constant) for k in tree.keys):
        return {str(k.value): value(v) for k, v in zip(tree.keys, tree.values, strict=True)}  # type: ignore[union-attr]
    raise ConfigError(f"{where}: policy_kwargs must be dict(...) or a mapping, got {text!r}")


def _residual_from_wrapper(spec: Any, where: str) -> tuple[str | None, float | None, int, str]:
    """``(base, scale, taps, correct)`` of an ``env_wrapper`` entry naming the residual
    wrapper."""
    if spec is None:
        return None, None, 0, "action"
    items = spec if isinstance(spec, list) else [spec]
    if len(items) != 1:
        raise ConfigError(f"{where}: env_wrapper: one wrapper ({RESIDUAL_WRAPPER}) at most")
    item = items[0]
    name, kwargs = (item, {}) if isinstance(item, str) else (next(iter(item), None), None)
    if isinstance(item, dict):
        if len(item) != 1:
            raise ConfigError(f"{where}: env_wrapper: one {{name: kwargs}} mapping per wrapper")
        kwargs = item[name] or {}
    if name != RESIDUAL_WRAPPER:
        raise ConfigError(
            f"{where}: env_wrapper {name!r} is not supported; the only one is {RESIDUAL_WRAPPER}"
        )
    if (
        not isinstance(kwargs, dict)
        or set(kwargs) - {"base", "scale", "taps", "correct"}
        or "base" not in kwargs
    ):
        raise ConfigError(
            f"{where}: env_wrapper {RESIDUAL_WRAPPER} takes base (a controller name), "
            f"scale, taps and correct, got {kwargs!r}"
        )
    scale = kwargs.get("scale", 0.3)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)):
        raise ConfigError(f"{where}: env_wrapper scale must be a number, got {scale!r}")
    taps = kwargs.get("taps", 0)
    if isinstance(taps, bool) or not isinstance(taps, int) or not (taps == 0 or 2 <= taps <= 200):
        raise ConfigError(
            f"{where}: env_wrapper taps must be 0 or an int in [2, 200], got {taps!r}"
        )
    correct = kwargs.get("correct", "action")
    if correct not in RESIDUAL_CORRECTIONS:
        raise ConfigError(
            f"{where}: env_wrapper correct must be one of {RESIDUAL_CORRECTIONS}, got {correct!r}"
        )
    return str(kwargs["base"]), float(scale), taps, str(correct)


def _policy_kwargs(raw: dict[str, Any], where: str, algo: str = "ppo") -> PolicyKwargs:
    allowed = ["activation_fn", "net_arch"]
    if algo == "recurrentppo":
        allowed += LSTM_POLICY_KWARGS
    unknown = set(raw) - set(allowed)
    if unknown:
        raise ConfigError(
            f"{where}: unknown policy_kwargs {sorted(unknown)}; allowed: {', '.join(allowed)}"
        )
    lstm: dict[str, int] = {}
    for key in LSTM_POLICY_KWARGS:
        if key in raw:
            v = raw[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{where}: policy_kwargs.{key} must be an int >= 1, got {v!r}")
            lstm[key] = v
    arch = raw.get("net_arch", [64, 64])
    if not isinstance(arch, list) or not all(
        isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in arch
    ):
        raise ConfigError(
            f"{where}: policy_kwargs.net_arch must be a list of positive ints, got {arch!r}"
        )
    act = raw.get("activation_fn", "relu")
    if act not in ACTIVATIONS:
        raise ConfigError(
            f"{where}: policy_kwargs.activation_fn must be one of {ACTIVATIONS}, got {act!r}"
        )
    return PolicyKwargs(tuple(arch), act, **lstm)


class YamlLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that also reads ``1e-1`` and ``3e5`` as floats. PyYAML follows
    YAML 1.1, whose floats need a dot (``1.0e-1``), so a plain ``3e-4`` was the string
    ``'3e-4'`` and ``--env-kwarg command_latency_s=1e-1`` was refused as not a number;
    YAML 1.2 and Python read it as a float. (The RL Zoo's ``!!float 3e-4`` still works.)"""


YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def yaml_load(text: str) -> Any:
    """``yaml.load`` with :class:`YamlLoader` (safe: no Python objects are built)."""
    return yaml.load(text, Loader=YamlLoader)


def yaml_problem(err: Exception) -> str:
    """A YAML parser's error in one line: what it found and where (the parser's own
    message spans several lines, with the offending line and a caret)."""
    problem = getattr(err, "problem", None)
    mark = getattr(err, "problem_mark", None)
    if problem and mark is not None:
        return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"
    return str(err).splitlines()[0].strip()


def load_config(
    algo: str,
    env_id: str,
    *,
    path: Path | None = None,
    env_kwargs: dict[str, Any] | None = None,
    n_timesteps: int | None = None,
) -> TrainConfig:
    """Read ``configs/<algo>.yml`` (or ``path``) for ``env_id`` and validate it.

    ``env_kwargs`` given here override the file's (key by key); ``n_timesteps`` too.
    """
    if algo not in ALGOS:
        raise ConfigError(f"unknown algorithm {algo!r}; known: {list(ALGOS)}")
    src: Path | Traversable = path if path is not None else CONFIG_DIR / f"{algo}.yml"
    if not src.is_file():
        raise ConfigError(f"config file {src} not found")
    try:
        doc = yaml_load(src.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"{src}: not a text (UTF-8) YAML file") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{src}: not valid YAML: {yaml_problem(err)}") from None
    if not isinstance(doc, dict) or "default" not in doc:
        raise ConfigError(f"{src}: needs a top-level 'default:' block")
    from gymnasium.envs.registration import registry

    import telesurg_env  # noqa: F401

    for key in doc:
        if key != "default" and key not in registry:
            raise ConfigError(f"{src}: block {key!r} is not a registered env id")
    if env_id not in registry:
        raise ConfigError(
            f"unknown env id {env_id!r}; registered TeleSurg ids: "
            f"{sorted(k for k in registry if k.startswith('TeleSurg/'))}"
        )
    base = _check_block(doc["default"], f"{src.name}:default", algo)
    over = _check_block(doc.get(env_id), f"{src.name}:{env_id}", algo)
    merged = {**base, **over}
    merged["env_kwargs"] = {
        **base.get("env_kwargs", {}),
        **over.get("env_kwargs", {}),
        **(env_kwargs or {}),
    }
    where = f"{src.name}:{env_id}"

    def pk_of(block: dict[str, Any]) -> dict[str, Any]:
        raw = block.get("policy_kwargs", {})
        return _parse_policy_kwargs(raw, where) if isinstance(raw, str) else raw

    pk = {**pk_of(base), **pk_of(over)}
    if "env_wrapper" in merged:
        if "residual" in merged or "residual_scale" in merged:
            raise ConfigError(f"{where}: give the residual as env_wrapper or residual, not both")
        w_base, w_scale, w_taps, w_correct = _residual_from_wrapper(merged["env_wrapper"], where)
        merged["residual"] = w_base
        merged["residual_taps"] = w_taps
        merged["residual_correct"] = w_correct
        if w_scale is not None:
            merged["residual_scale"] = w_scale
    noise = merged.get("action_noise_sigma")
    if "noise_type" in merged or "noise_std" in merged:
        if merged.get("noise_type") != "normal" or "noise_std" not in merged:
            raise ConfigError(
                f"{where}: noise_type must be 'normal' with a noise_std, got "
                f"{merged.get('noise_type')!r}"
            )
        noise = merged["noise_std"]
    hyper = {
        k: v
        for k, v in merged.items()
        if k not in _NOT_ALGO_KWARGS and k not in ("policy", "n_timesteps")
    }
    steps = int(merged.get("n_timesteps", 100_000)) if n_timesteps is None else int(n_timesteps)
    if steps <= 0:
        raise ConfigError(f"n_timesteps must be > 0, got {steps}")
    residual = merged.get("residual")
    if residual is not None:
        from baselines.registry import CONTROLLERS

        if residual not in CONTROLLERS:
            raise ConfigError(
                f"residual must be a controller name {sorted(CONTROLLERS)} or null, "
                f"got {residual!r}"
            )
    return TrainConfig(
        algo=algo,
        env_id=env_id,
        policy=merged.get("policy", "MlpPolicy"),
        n_timesteps=steps,
        n_envs=int(merged.get("n_envs", 1)),
        residual=residual,
        residual_scale=float(merged.get("residual_scale", 0.3)),
        residual_taps=int(merged.get("residual_taps", 0)),
        residual_correct=str(merged.get("residual_correct", "action")),
        env_kwargs=merged["env_kwargs"],
        policy_kwargs=_policy_kwargs(pk, where, algo),
        hyperparams=hyper,
        action_noise_sigma=None if noise is None else float(noise),
    )
