"""``telesurg tune``: hyperparameter search the RL Baselines3 Zoo way, with Optuna.

A study lives in an Optuna storage (``sqlite:///PATH``): re-running the same command
continues it, until it holds ``n_trials`` finished (complete or pruned) trials. Each
trial draws hyperparameters (:func:`sample_hyperparams`: the Zoo's usual PPO / SAC /
TD3 ranges), trains ``steps`` env steps of the algorithm's committed config
(``configs/<algo>.yml``: env kwargs, the rest of the hyperparameters) and is scored by
the mean reward of its best seeded evaluation (:class:`agents.train.SeededEvalCallback`:
the held-out seeds ``10 000 + seed``, the same at every evaluation and every trial).
After each evaluation the trial reports its score; Optuna's median pruner stops a trial
whose score is below the median of the earlier trials at the same evaluation (after
``n_startup_trials`` trials and the first third of the evaluations, as the Zoo does).

With ``ray_address``, the trials run as Ray tasks (one CPU each) that load the study
from the same storage and run one trial each: the storage must be reachable from every
worker (a SQLite file on a shared disk for a local or one-machine cluster; a database
server URL for a real cluster).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from agents.config import ALGOS, PolicyKwargs, load_config, settings_changed
from agents.train import (
    EVAL_SEED_OFFSET,
    SeededEvalCallback,
    _algo_class,
    chunk_steps,
    make_training_env,
    planned_steps,
)
from telesurg.preflight import check_ray_address, check_storage

__all__ = [
    "TrialEval",
    "TuneSettings",
    "check_storage",
    "finished_trials",
    "objective",
    "run_tune",
    "sample_hyperparams",
    "summary",
]

#: Network sizes the sampler chooses among (the Zoo's "small" / "medium").
NET_ARCHS = {"small": (64, 64), "medium": (256, 256)}


@dataclass(frozen=True)
class TuneSettings:
    """One study's settings (everything but the storage and the study's name).

    Attributes
    ----------
    algo : str
        One of :data:`agents.config.ALGOS`.
    env_id : str
        Gymnasium id (default ``TeleSurg/LeadScrew-v0``).
    steps : int
        Env steps per trial, >= 1 (rounded up to whole rollouts, as ``telesurg train``).
    n_evaluations : int
        Evaluations per trial (evenly spaced; the pruner's steps), >= 1.
    n_eval_episodes : int
        Episodes per evaluation, >= 1.
    n_envs : int or None
        Parallel training envs (default: the config's).
    seed : int
        Training seed of every trial (so trials differ only in their hyperparameters).
    n_startup_trials : int
        Trials before the pruner and the TPE sampler start deciding.
    env_kwargs : dict
        Env kwargs over the config's.
    """

    algo: str
    env_id: str = "TeleSurg/LeadScrew-v0"
    steps: int = 20_000
    n_evaluations: int = 4
    n_eval_episodes: int = 3
    n_envs: int | None = None
    seed: int = 0
    n_startup_trials: int = 5
    env_kwargs: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {list(ALGOS)}, got {self.algo!r}")
        for name in ("steps", "n_evaluations", "n_eval_episodes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if self.n_envs is not None and (not isinstance(self.n_envs, int) or self.n_envs < 1):
            raise ValueError(f"n_envs must be an int >= 1, got {self.n_envs!r}")
        if not isinstance(self.seed, int) or not 0 <= self.seed < 9_000:
            raise ValueError(f"seed must be an int in [0, 9000), got {self.seed!r}")
        if not isinstance(self.n_startup_trials, int) or self.n_startup_trials < 0:
            raise ValueError(f"n_startup_trials must be an int >= 0, got {self.n_startup_trials!r}")


def sample_hyperparams(trial: Any, algo: str, budget_per_env: int) -> dict[str, Any]:
    """The Zoo's usual search space of ``algo`` (``rl_zoo3.hyperparams_opt``), drawn
    from ``trial``: hyperparameters plus ``policy_kwargs`` (a :class:`PolicyKwargs`).

    On-policy rollouts (``n_steps``) are capped at ``budget_per_env`` (the largest
    power of two not above it), so that a short trial still updates.
    """
    arch = NET_ARCHS[trial.suggest_categorical("net_arch", list(NET_ARCHS))]
    act = trial.suggest_categorical("activation_fn", ["tanh", "relu"])
    lr = trial.suggest_float("learning_rate", 1e-5, 1e-2, log=True)
    gamma = trial.suggest_categorical("gamma", [0.9, 0.95, 0.98, 0.99, 0.995, 0.999])
    if algo in ("ppo", "recurrentppo"):
        n_steps = trial.suggest_categorical("n_steps", [64, 128, 256, 512, 1024, 2048])
        cap = 2 ** int(math.floor(math.log2(max(budget_per_env, 2))))
        n_steps = min(n_steps, cap)
        batch = trial.suggest_categorical("batch_size", [32, 64, 128, 256])
        hp: dict[str, Any] = {
            "learning_rate": lr,
            "gamma": gamma,
            "n_steps": n_steps,
            "batch_size": min(batch, n_steps),
            "n_epochs": trial.suggest_categorical("n_epochs", [1, 5, 10, 20]),
            "gae_lambda": trial.suggest_categorical(
                "gae_lambda", [0.8, 0.9, 0.92, 0.95, 0.98, 0.99, 1.0]
            ),
            "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3, 0.4]),
            "ent_coef": trial.suggest_float("ent_coef", 1e-8, 0.1, log=True),
            "max_grad_norm": trial.suggest_categorical("max_grad_norm", [0.3, 0.5, 1.0, 2.0]),
        }
        lstm = {}
        if algo == "recurrentppo":
            lstm = {"lstm_hidden_size": trial.suggest_categorical("lstm_hidden_size", [32, 64])}
        hp["policy_kwargs"] = PolicyKwargs(arch, act, **lstm)
        return hp
    train_freq = trial.suggest_categorical("train_freq", [1, 4, 8, 16, 32])
    hp = {
        "learning_rate": lr,
        "gamma": gamma,
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256, 512]),
        "buffer_size": trial.suggest_categorical("buffer_size", [10_000, 100_000, 1_000_000]),
        "learning_starts": trial.suggest_categorical("learning_starts", [0, 1000, 10_000]),
        "tau": trial.suggest_categorical("tau", [0.001, 0.005, 0.01, 0.02, 0.05]),
        "train_freq": train_freq,
        "gradient_steps": train_freq,
        "policy_kwargs": PolicyKwargs(arch, act),
    }
    # A short trial must leave room for updates after the first samples.
    hp["learning_starts"] = min(hp["learning_starts"], budget_per_env // 2)
    if algo == "td3":
        hp["action_noise_sigma"] = trial.suggest_float("noise_std", 0.0, 0.5)
    return hp


class TrialEval(SeededEvalCallback):
    """:class:`~agents.train.SeededEvalCallback` that reports each evaluation to an
    Optuna trial and stops training when the pruner says so (the Zoo's
    ``TrialEvalCallback``)."""

    def __init__(self, trial: Any, eval_env: Any, **kwargs: Any) -> None:
        super().__init__(eval_env, **kwargs)
        self.trial = trial
        self.pruned = False
        self.n_reports = 0

    def evaluate(self) -> bool:
        """Evaluate on the fixed seeds, report the score, ask the pruner."""
        out = super().evaluate()
        self.trial.report(float(self.last_mean_reward), self.n_reports)
        self.n_reports += 1
        if self.trial.should_prune():
            self.pruned = True
        return out

    def _on_step(self) -> bool:
        return not self.pruned


def objective(trial: Any, settings: TuneSettings) -> float:
    """Train one trial and return its best seeded evaluation's mean reward; raise
    ``optuna.TrialPruned`` when the median pruner stops it."""
    import optuna
    import torch
    from stable_baselines3.common.utils import set_random_seed

    s = settings
    cfg = load_config(s.algo, s.env_id, env_kwargs=dict(s.env_kwargs), n_timesteps=s.steps)
    if s.n_envs is not None:
        cfg = replace(cfg, n_envs=s.n_envs)
    hp = sample_hyperparams(trial, s.algo, max(1, s.steps // cfg.n_envs))
    pk: PolicyKwargs = hp.pop("policy_kwargs")
    noise = hp.pop("action_noise_sigma", None)
    cfg = replace(
        cfg,
        hyperparams={**cfg.hyperparams, **hp},
        policy_kwargs=pk,
        action_noise_sigma=noise if noise is not None else cfg.action_noise_sigma,
    )
    cfg = replace(cfg, n_timesteps=planned_steps(cfg))
    chunk = chunk_steps(cfg)
    eval_every = max(chunk, math.ceil(cfg.n_timesteps / s.n_evaluations / chunk) * chunk)
    set_random_seed(s.seed)
    torch.set_num_threads(1)
    env = make_training_env(cfg, seed=s.seed)
    eval_env = make_training_env(cfg, seed=EVAL_SEED_OFFSET + s.seed, n_envs=1)
    kwargs = dict(cfg.hyperparams)
    if s.algo == "td3" and cfg.action_noise_sigma:
        from stable_baselines3.common.noise import NormalActionNoise

        n_act = int(np.prod(env.action_space.shape))
        kwargs["action_noise"] = NormalActionNoise(
            np.zeros(n_act), cfg.action_noise_sigma * np.ones(n_act)
        )
    model = _algo_class(s.algo)(
        cfg.policy,
        env,
        seed=s.seed,
        device="cpu",
        verbose=0,
        policy_kwargs=cfg.policy_kwargs.to_sb3(),
        **kwargs,
    )
    evaluator = TrialEval(
        trial,
        eval_env,
        eval_seed=EVAL_SEED_OFFSET + s.seed,
        eval_every=eval_every,
        n_eval_episodes=s.n_eval_episodes,
        deterministic=True,
        verbose=0,
    )
    try:
        model.learn(total_timesteps=cfg.n_timesteps, callback=evaluator)
    finally:
        env.close()
        eval_env.close()
    trial.set_user_attr("n_timesteps", int(model.num_timesteps))
    # What was trained (the params as drawn, n_steps capped): for the record.
    trial.set_user_attr(
        "hyperparams", {**hp, "policy_kwargs": pk.as_dict(), "action_noise_sigma": noise}
    )
    if evaluator.pruned:
        raise optuna.TrialPruned()
    if evaluator.n_reports == 0:
        raise optuna.TrialPruned(f"no evaluation ran in {model.num_timesteps} steps (no update)")
    return float(evaluator.best_mean_reward)


def _study(storage: str, study_name: str, settings: TuneSettings, *, create: bool) -> Any:
    import optuna

    sampler = optuna.samplers.TPESampler(
        n_startup_trials=settings.n_startup_trials, seed=settings.seed
    )
    pruner = optuna.pruners.MedianPruner(
        n_startup_trials=settings.n_startup_trials,
        n_warmup_steps=settings.n_evaluations // 3,
    )
    if create:
        study = optuna.create_study(
            study_name=study_name,
            storage=storage,
            load_if_exists=True,
            direction="maximize",
            sampler=sampler,
            pruner=pruner,
        )
        _check_same_settings(study, study_name, storage, settings)
        return study
    return optuna.load_study(study_name=study_name, storage=storage, sampler=sampler, pruner=pruner)


def _settings_record(settings: TuneSettings) -> dict[str, Any]:
    """``settings`` as the study stores them (JSON values; the env kwargs a mapping)."""
    import json

    raw = {**asdict(settings), "env_kwargs": dict(settings.env_kwargs)}
    return json.loads(json.dumps(raw, default=str, sort_keys=True))


def _check_same_settings(study: Any, study_name: str, storage: str, settings: TuneSettings) -> None:
    """A study's trials are compared with each other, so a study continues only with
    the settings it was made with (the algorithm, env, budget...): the first run stores
    them, and a later run with others is refused before any trial (another algorithm's
    hyperparameters fail in every trial; another env's scores are not comparable)."""
    record = _settings_record(settings)
    stored = study.user_attrs.get("settings")
    if stored is None:
        study.set_user_attr("settings", record)
        return
    changed = settings_changed(stored, record)
    if changed is not None:
        was, now = changed
        raise ValueError(
            f"study {study_name!r} in {storage} was made with {was}; this run asks for "
            f"{now}: continue it with its own settings, or give another --study-name"
        )


def finished_trials(study: Any) -> int:
    """Trials of ``study`` that ended (complete or pruned; failed ones are retried)."""
    import optuna

    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return sum(t.state in states for t in study.trials)


def _run_one(storage: str, study_name: str, settings: TuneSettings) -> None:
    """One trial of the stored study (a Ray task's body)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = _study(storage, study_name, settings, create=False)
    study.optimize(lambda t: objective(t, settings), n_trials=1, catch=(ValueError,))


def run_tune(
    settings: TuneSettings,
    *,
    n_trials: int,
    study_name: str,
    storage: str,
    ray_address: str | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> Any:
    """Run (or continue) the study until it has ``n_trials`` finished trials; return it.

    Parameters
    ----------
    settings : TuneSettings
        What a trial trains and how it is scored.
    n_trials : int
        Finished trials the study should hold, >= 1 (a study that has them already
        runs none).
    study_name : str
        The study's name in ``storage`` (non-empty).
    storage : str
        Optuna storage URL, e.g. ``sqlite:///runs/tune.db``.
    ray_address : str, optional
        Run the trials as Ray tasks on this cluster (``"local"``: start one here); needs
        the ``ray`` extra.
    workers : int, optional
        With Ray and ``"local"``: CPUs of the local instance (default: all).
    """
    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 1:
        raise ValueError(f"n_trials must be an int >= 1, got {n_trials!r}")
    if not isinstance(study_name, str) or not study_name.strip():
        raise ValueError(f"study_name must be a non-empty string, got {study_name!r}")
    check_storage(storage)
    check_ray_address(ray_address)
    ray = None
    if ray_address is not None:
        try:
            import ray
        except ImportError:
            raise ValueError(
                "--ray-address needs Ray, which is not installed: pip install ray (the 'ray' extra)"
            ) from None
    try:
        import optuna
    except ImportError:
        raise ValueError(
            "Optuna is not installed: pip install optuna sb3-contrib (the 'tune' extra)"
        ) from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    from sqlalchemy.exc import SQLAlchemyError

    try:
        study = _study(storage, study_name, settings, create=True)
    except (SQLAlchemyError, ImportError) as err:
        # A database that cannot be reached (a server, a driver that is not installed):
        # one line, before any trial.
        raise ValueError(f"--storage {storage}: cannot open the study's database ({err})") from None
    todo = n_trials - finished_trials(study)
    if todo <= 0:
        return study
    if ray is None:
        study.optimize(
            lambda t: objective(t, settings),
            n_trials=todo,
            catch=(ValueError,),
            show_progress_bar=progress,
        )
        return study
    try:
        ray.init(
            address=None if ray_address == "local" else ray_address,
            ignore_reinit_error=True,
            include_dashboard=False,
            num_cpus=workers if ray_address == "local" else None,
        )
    except (ConnectionError, RuntimeError) as err:
        # ("auto" with no cluster running, a head that answers but is not Ray's.)
        raise ValueError(f"--ray-address {ray_address}: Ray could not connect ({err})") from None
    task = ray.remote(num_cpus=1)(_run_one)
    ray.get([task.remote(storage, study_name, settings) for _ in range(todo)])
    return _study(storage, study_name, settings, create=False)


def summary(study: Any) -> str:
    """A few lines: trials by state and the best trial's score and parameters."""
    import optuna

    counts: dict[str, int] = {}
    for t in study.trials:
        counts[t.state.name.lower()] = counts.get(t.state.name.lower(), 0) + 1
    lines = [
        f"study {study.study_name}: {len(study.trials)} trials ("
        + ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
        + ")"
    ]
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if done:
        best = study.best_trial
        lines.append(f"best: trial {best.number}, mean eval reward {best.value:.4g}")
        lines += [f"  {k}: {v}" for k, v in sorted(best.params.items())]
    return "\n".join(lines)
