"""Hyperparameter search for the baselines: rl-zoo3's search space in Optuna studies that sweep
jobs share through one storage.

- :func:`sample_hyperparams`: one trial's hyperparameters, in the vocabulary of
  :data:`tradyn_agent.baselines.HYPERPARAMS` (JSON values), drawn from rl-zoo3's space
  (``rl_zoo3/hyperparams_opt.py``) with the changes listed in :data:`SEARCH_SPACE_CHANGES`.
- :func:`open_study`: an Optuna study (TPE sampler, median pruner, as rl-zoo3's ``--optimize``)
  in a journal file or a database URL, created or joined by every worker.
- :func:`run_trials`: one worker's share of a study: it trains and scores trials until the study
  has its trials, resuming a trial of its own that a stop interrupted.
- :func:`study_summary` and :func:`zoo_config`: a finished study as a table and as the rl-zoo3
  config of its best trial.

A trial trains one seed on the training terrains under the benchmark's objective
(``reward_mode="terminal"``) and is scored by the mean episode return on tasks of the tuning
split (never the test split), at evenly spaced budgets that the pruner reads.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tradyn_agent.baselines.evaluation import evaluate_run
from tradyn_agent.baselines.hyperparams import ALGOS, ENV_ID, GOAL_ENV_ID, HYPERPARAMS, REWARD_MODE, check_hyperparams
from tradyn_agent.baselines.training import train_baseline
from tradyn_agent.infra.files import write_json

if TYPE_CHECKING:
    import optuna

SEARCH_SPACE_CHANGES = {
    "batch_size": "2**5 .. 2**10 (PPO) and 2**5 .. 2**11 (off-policy), where rl-zoo3 draws from 2**2: "
    "rl-zoo3's own comments give 2**5 as the lower end, and batches of 4 make a 500k-step trial take hours",
    "n_envs (PPO)": "4, 8 or 16 envs (rl-zoo3 keeps its config's n_envs)",
    "normalize (PPO)": "VecNormalize off, on observations, or on observations and rewards (rl-zoo3 keeps its "
    "config's choice)",
    "use_sde (PPO)": "state-dependent exploration on or off (rl-zoo3 keeps its config's; the PPO preset has it on, "
    "from rl-zoo3's Pendulum-v1 config, and with it a configuration that learns the task without it scored a "
    "return of -22 after 125,000 steps)",
    "net_arch (SAC + HER)": "adds 'verybig' (512x512x512), as rl-zoo3's sampler notes for HER",
}
"""Where the space departs from rl-zoo3 2.9.2's ``hyperparams_opt.py``, and why."""

_OFF_POLICY_NETS = {"small": [64, 64], "medium": [256, 256], "big": [400, 300], "verybig": [512, 512, 512]}
_PPO_NETS = {"tiny": [64], "small": [64, 64], "medium": [256, 256]}
_NORMALIZE = {"none": False, "obs": {"norm_obs": True, "norm_reward": False}, "obs+reward": True}
TRAIN_FILES_KEPT = ("curve.json",)
"""What a finished trial's folder keeps (models, checkpoints and replay buffers are deleted)."""


def sample_hyperparams(trial: optuna.Trial, algo: str) -> dict[str, Any]:
    """Hyperparameters of one trial for ``algo``, replacing entries of ``HYPERPARAMS[algo]``."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {list(ALGOS)}")
    gamma = 1.0 - trial.suggest_float("one_minus_gamma", 1e-4, 0.03, log=True)
    learning_rate = trial.suggest_float("learning_rate", 1e-5, 2e-3, log=True)
    if algo == "ppo":
        net = _PPO_NETS[trial.suggest_categorical("net_arch", list(_PPO_NETS))]
        return {
            "n_envs": trial.suggest_categorical("n_envs", [4, 8, 16]),
            "use_sde": trial.suggest_categorical("use_sde", [False, True]),
            "normalize": _NORMALIZE[trial.suggest_categorical("normalize", list(_NORMALIZE))],
            "n_steps": 2 ** trial.suggest_int("n_steps_pow", 5, 12),
            "batch_size": 2 ** trial.suggest_int("batch_size_pow", 5, 10),
            "gamma": gamma,
            "gae_lambda": 1.0 - trial.suggest_float("one_minus_gae_lambda", 1e-4, 0.1, log=True),
            "learning_rate": learning_rate,
            "ent_coef": trial.suggest_float("ent_coef", 1e-8, 0.1, log=True),
            "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3, 0.4]),
            "n_epochs": trial.suggest_categorical("n_epochs", [1, 5, 10, 20]),
            "max_grad_norm": trial.suggest_float("max_grad_norm", 0.3, 2.0),
            "policy_kwargs": {
                "net_arch": {"pi": net, "vf": net},
                "activation_fn": trial.suggest_categorical("activation_fn", ["tanh", "relu"]),
            },
        }
    train_freq = trial.suggest_int("train_freq", 1, 10)
    nets = list(_OFF_POLICY_NETS) if algo == "sac-her" else ["small", "medium", "big"]
    params: dict[str, Any] = {
        "gamma": gamma,
        "learning_rate": learning_rate,
        "batch_size": 2 ** trial.suggest_int("batch_size_pow", 5, 11),
        "train_freq": train_freq,
        "gradient_steps": train_freq,  # rl-zoo3: one gradient step per env step
        "tau": trial.suggest_float("tau", 1e-3, 0.08, log=True),
        "policy_kwargs": {"net_arch": _OFF_POLICY_NETS[trial.suggest_categorical("net_arch", nets)]},
    }
    if algo == "td3":
        noise = trial.suggest_categorical("noise_type", ["ornstein-uhlenbeck", "normal", None])
        std = trial.suggest_float("noise_std", 0.0, 0.5)
        params |= {"noise_type": noise, "noise_std": std} if noise is not None else {"noise_type": None}
    if algo == "sac-her":
        params["replay_buffer_kwargs"] = {
            "n_sampled_goal": trial.suggest_int("n_sampled_goal", 1, 5),
            "goal_selection_strategy": trial.suggest_categorical(
                "goal_selection_strategy", ["final", "episode", "future"]
            ),
            "copy_info_dict": True,
        }
    return params


def _optuna():
    try:
        import optuna
    except ImportError as exc:
        raise ImportError("hyperparameter search needs Optuna: pip install 'tradyn[tune]'") from exc
    return optuna


def make_storage(storage: str | Path) -> optuna.storages.BaseStorage:
    """An Optuna storage: a database URL (``sqlite:///...``, ``postgresql://...``) as it is, else a
    journal file at that path (its folder is created), which workers on one machine or on a
    shared file system use together."""
    optuna = _optuna()
    text = str(storage)
    if "://" in text:
        return optuna.storages.RDBStorage(text)
    from optuna.storages.journal import JournalFileBackend

    Path(text).parent.mkdir(parents=True, exist_ok=True)
    return optuna.storages.JournalStorage(JournalFileBackend(text))


def open_study(
    storage: str | Path, study: str, sampler_seed: int, n_startup_trials: int, n_warmup_steps: int
) -> optuna.Study:
    """Create or join the study ``study`` in ``storage``: maximise the return, TPE sampler
    (multivariate, ``n_startup_trials`` random trials first) and median pruner (from
    ``n_startup_trials`` trials on, after ``n_warmup_steps`` reported budgets), as rl-zoo3.

    The sampler's seed is ``sampler_seed`` plus the number of trials the study already holds: a
    seeded sampler would otherwise replay its earlier draws when a worker restarts, and a replayed
    draw would find its earlier trial's folder (named by the hyperparameters) and count its scores
    twice."""
    optuna = _optuna()
    backend = make_storage(storage)
    try:
        n_before = len(optuna.load_study(study_name=study, storage=backend).trials)
    except KeyError:
        n_before = 0
    sampler = optuna.samplers.TPESampler(
        n_startup_trials=n_startup_trials, seed=sampler_seed + n_before, multivariate=True
    )
    pruner = optuna.pruners.MedianPruner(n_startup_trials=n_startup_trials, n_warmup_steps=n_warmup_steps)
    return optuna.create_study(
        storage=backend,
        study_name=study,
        direction="maximize",
        sampler=sampler,
        pruner=pruner,
        load_if_exists=True,
    )


def load_existing_study(storage: str | Path, study: str) -> optuna.Study | None:
    """The study ``study`` of ``storage``, or None where no job has created it yet (reading
    creates nothing, unlike :func:`open_study`)."""
    optuna = _optuna()
    try:
        return optuna.load_study(study_name=study, storage=make_storage(storage))
    except KeyError:
        return None


def eval_budgets(total_timesteps: int, n_evaluations: int) -> list[int]:
    """``n_evaluations`` evenly spaced env-step budgets ending at ``total_timesteps``."""
    if n_evaluations < 1 or total_timesteps < n_evaluations:
        raise ValueError(f"need 1 <= n_evaluations <= total_timesteps, got {n_evaluations} and {total_timesteps}")
    return [round(total_timesteps * (k + 1) / n_evaluations) for k in range(n_evaluations)]


def _digest(params: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:16]


def _finished(study: optuna.Study) -> int:
    """Trials that count toward the study's ``n_trials``: complete, pruned, and failed ones other
    than those a stop interrupted (those are tried again)."""
    states = _optuna().trial.TrialState
    return sum(
        t.state in (states.COMPLETE, states.PRUNED) or (t.state == states.FAIL and not t.user_attrs.get("stopped"))
        for t in study.get_trials(deepcopy=False)
    )


def _running(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return [t for t in study.get_trials(deepcopy=False) if t.state == _optuna().trial.TrialState.RUNNING]


def run_trials(
    algo: str,
    study: optuna.Study,
    n_trials: int,
    total_timesteps: int,
    folder: str | Path,
    worker: str,
    *,
    n_evaluations: int = 4,
    eval_tasks: int = 50,
    eval_seed: int = 0,
    train_seed: int = 0,
    reward_mode: str = REWARD_MODE,
) -> list[dict[str, Any]]:
    """Run trials of ``study`` until it holds ``n_trials`` finished (complete, pruned or failed) or
    running trials; returns the trials this call ran.

    Each trial trains ``algo`` (seed ``train_seed``) to ``total_timesteps`` env steps, scored at
    :func:`eval_budgets` by the mean return under ``reward_mode`` on the first ``eval_tasks``
    tasks of ``tuning``/``eval_seed``; the pruner may end it at any budget. A trial of this
    ``worker`` left running by a stop is marked failed and its hyperparameters are tried again
    first: its folder (``folder/trials/<hash of the hyperparameters>``) holds its checkpoints and
    scores, so the retry resumes the training. A finished trial's folder keeps only
    :data:`TRAIN_FILES_KEPT`.
    """
    optuna = _optuna()
    states = optuna.trial.TrialState
    folder = Path(folder)
    for stale in _running(study):
        if stale.user_attrs.get("worker") == worker:
            # Optuna's public API fails stale trials by heartbeat only; this worker knows its own.
            study._storage.set_trial_user_attr(stale._trial_id, "stopped", True)
            study._storage.set_trial_state_values(stale._trial_id, states.FAIL)
            study.enqueue_trial(stale.params, user_attrs={"retry_of": stale.number}, skip_if_exists=False)
    budgets = eval_budgets(total_timesteps, n_evaluations)
    ran = []
    while _finished(study) + len(_running(study)) < n_trials:
        trial = study.ask()
        trial.set_user_attr("worker", worker)
        params = sample_hyperparams(trial, algo)
        trial_dir = folder / "trials" / _digest(params)
        trial.set_user_attr("hyperparams", params)
        trial.set_user_attr("folder", str(trial_dir.relative_to(folder)))
        t0 = time.perf_counter()
        try:
            check_hyperparams(algo, {**HYPERPARAMS[algo], **params})
            value, state, curve = _train_and_score(
                algo, params, budgets, trial, trial_dir, (eval_tasks, "tuning", eval_seed, reward_mode), train_seed
            )
        # A sampled combination SB3 refuses: the trial fails (and counts), the study goes on.
        except (ValueError, RuntimeError) as exc:
            trial.set_user_attr("error", f"{type(exc).__name__}: {exc}")
            study.tell(trial, state=states.FAIL)
            ran.append({"number": trial.number, "state": "FAIL", "error": f"{type(exc).__name__}: {exc}"})
            continue
        wall = time.perf_counter() - t0
        trial.set_user_attr("wall_time_s", wall)
        trial.set_user_attr("env_steps", curve[-1]["env_steps"])
        study.tell(trial, value if state == states.COMPLETE else None, state=state)
        write_json(trial_dir / "curve.json", curve)
        for path in trial_dir.iterdir():
            if path.name not in TRAIN_FILES_KEPT:
                shutil.rmtree(path) if path.is_dir() else path.unlink()
        ran.append({"number": trial.number, "state": state.name, "value": value, "params": params, "wall_time_s": wall})
    return ran


def _train_and_score(
    algo: str,
    params: dict[str, Any],
    budgets: Sequence[int],
    trial: optuna.Trial,
    trial_dir: Path,
    evaluation: tuple[int, str, int, str],
    train_seed: int,
) -> tuple[float, Any, list[dict[str, Any]]]:
    """Train to each budget, report its score; ``(last score, COMPLETE or PRUNED, curve)``."""
    states = _optuna().trial.TrialState
    train_dir = trial_dir / "train"
    curve_path = trial_dir / "curve.json"
    curve: list[dict[str, Any]] = json.loads(curve_path.read_text()) if curve_path.is_file() else []
    mode = evaluation[3]
    for step, budget in enumerate(budgets):
        done = next((point for point in curve if point["budget"] == budget), None)
        if done is None:
            train_baseline(algo, budget, train_seed, train_dir, progress=False, hyperparams=params, reward_mode=mode)
            done = {"budget": budget, **evaluate_run(algo, train_seed, train_dir, *evaluation)}
            done.pop("per_task")
            curve.append(done)
            write_json(curve_path, curve)
        trial.report(done["return"], step)
        if trial.should_prune():
            return done["return"], states.PRUNED, curve
    return curve[-1]["return"], states.COMPLETE, curve


def study_summary(study: optuna.Study) -> dict[str, Any]:
    """The study's trials (number, state, score, env steps, wall time, hyperparameters), its best
    trial, and parameter importances (Optuna's default evaluator, where it can compute them)."""
    optuna = _optuna()
    trials = study.get_trials(deepcopy=False)
    rows = [
        {
            "number": t.number,
            "state": t.state.name,
            "value": t.value,
            "env_steps": t.user_attrs.get("env_steps"),
            "wall_time_s": t.user_attrs.get("wall_time_s"),
            "stopped": bool(t.user_attrs.get("stopped")),
            "enqueued": t.user_attrs.get("enqueued"),
            "params": t.params,
        }
        for t in trials
    ]
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    best = max(complete, key=lambda t: t.value) if complete else None
    try:
        importance = {k: float(v) for k, v in optuna.importance.get_param_importances(study).items()}
    except (RuntimeError, ValueError):  # too few complete trials
        importance = {}
    return {
        "study": study.study_name,
        "trials": rows,
        "best": None
        if best is None
        else {"number": best.number, "value": best.value, "hyperparams": best.user_attrs["hyperparams"]},
        "importance": importance,
    }


def zoo_config(algo: str, hyperparams: Mapping[str, Any], n_timesteps: int, note: str) -> str:
    """An rl-zoo3 config (YAML text) of ``HYPERPARAMS[algo]`` updated by ``hyperparams``, with the
    comment ``note`` on top; dict values are written as rl-zoo3's ``"dict(...)"`` strings."""
    params = {**HYPERPARAMS[algo], **hyperparams}
    lines = [f"# {line}" if line else "#" for line in note.splitlines()]
    lines += [f"{GOAL_ENV_ID if algo == 'sac-her' else ENV_ID}:", f"  n_timesteps: !!float {n_timesteps:.0e}"]
    for key, value in params.items():
        lines.append(f"  {key}: {_yaml_value(key, value)}")
    return "\n".join(lines) + "\n"


def _yaml_value(key: str, value: Any) -> str:
    if key == "policy_kwargs" and isinstance(value, Mapping) and "activation_fn" in value:
        # rl-zoo3 evaluates this string with torch.nn in scope as nn
        fn = {"tanh": "nn.Tanh", "relu": "nn.ReLU", "elu": "nn.ELU", "leaky_relu": "nn.LeakyReLU"}[
            value["activation_fn"]
        ]
        rest = ", ".join(f"{k}={v!r}" for k, v in value.items() if k != "activation_fn")
        return f'"dict({rest}, activation_fn={fn})"'
    if isinstance(value, Mapping):
        return '"dict(' + ", ".join(f"{k}={v!r}" for k, v in value.items()) + ')"'
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, str):
        return f"'{value}'"
    if value is None:
        return "null"
    if isinstance(value, float):
        return f"!!float {value!r}"
    return json.dumps(value)
