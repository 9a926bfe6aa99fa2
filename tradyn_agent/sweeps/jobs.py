"""Job kinds of a sweep and the function every worker runs.

A job kind is a :class:`JobKind`: the fields its config takes (:class:`Field`), an optional
``prepare`` hook that checks the config further and resolves paths before anything runs, and
``run(config, folder) -> result``, a pure function of the JSON-serialisable config that writes
only into its job folder. :func:`run_job` wraps it: it sets the thread count, times it, and ends
by writing ``result.json`` (or ``error.json`` with the error's type, message and traceback).
Kinds register in :data:`KINDS` through :func:`register_kind`; this module registers
``baseline``, ``planning``, ``recipe`` and ``tune`` (trials of an Optuna study shared through one
storage, :mod:`tradyn_agent.baselines.tuning`).

Workers import this module (the local executor's spawned processes and Ray's workers alike), so
a kind must be registered at import time of this module for workers to know it.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import shutil
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tradyn_env  # noqa: F401 - registers TerrainUnicycle-v0 in every worker that runs a job
from tradyn_agent.infra.files import write_json
from tradyn_agent.infra.interrupts import JobInterrupted
from tradyn_agent.infra.provenance import machine_description, run_metadata
from tradyn_env.checks import NonNegFloat, NonNegInt, PositiveInt, declared_check

RESULT_FILE = "result.json"
ERROR_FILE = "error.json"
ATTEMPTS_FILE = "attempts.json"
"""Earlier attempts of a job that ended without a result (stopped or failed): their times."""
TIMING_KEYS = frozenset({"wall_time_s", "decision_time_s", "seconds", "cpu_time_s", "earlier_attempts"})
"""Keys of ``result.json`` that hold measured times (they differ between runs of the same job)."""

_REQUIRED = object()


@dataclass(frozen=True)
class Field:
    """One config field of a job kind: its accepted types, its default (absent: required) and a
    short ``help`` (shown when the field is missing).

    ``bool`` is never accepted where ``int`` or ``float`` is asked for, and ``int`` is accepted
    where ``float`` is (and converted: ``lr = 1`` in a sweep file means 1.0).
    """

    types: type | tuple[type, ...]
    default: Any = _REQUIRED
    help: str = ""
    check: Any = None
    """A constraint of :mod:`tradyn_env.checks` (``PositiveInt``, ``NonNegInt``, ...) that a given
    value other than None must meet, in the same words as the configs' fields."""

    @property
    def required(self) -> bool:
        return self.default is _REQUIRED


@dataclass(frozen=True)
class JobKind:
    """A job kind: config fields, an optional check/resolve hook and the function that runs a job.

    Attributes:
        name: the ``kind`` value in sweep files.
        fields: field name -> :class:`Field` (names other than these are refused).
        run: ``run(config, folder) -> result`` (JSON-serialisable dict); writes only under
            ``folder``; ``config`` holds every field, defaults filled in.
        prepare: ``prepare(config, base_dir) -> config`` run when the sweep file is read, before
            anything runs: further checks (raise ValueError/TypeError naming the field) and
            resolution of relative paths against ``base_dir`` (the sweep file's folder).
    """

    name: str
    fields: Mapping[str, Field]
    run: Callable[[dict[str, Any], Path], dict[str, Any]]
    prepare: Callable[[dict[str, Any], Path], dict[str, Any]] | None = None


KINDS: dict[str, JobKind] = {}
"""Registered job kinds by name."""


def register_kind(kind: JobKind) -> JobKind:
    """Add ``kind`` to :data:`KINDS` (a name can be registered once)."""
    if kind.name in KINDS:
        raise ValueError(f"job kind {kind.name!r} is already registered")
    KINDS[kind.name] = kind
    return kind


def _type_name(types: type | tuple[type, ...]) -> str:
    types = types if isinstance(types, tuple) else (types,)
    return " or ".join({dict: "table", list: "array", type(None): "none"}.get(t, t.__name__) for t in types)


def _type_ok(value: Any, types: type | tuple[type, ...]) -> bool:
    types = types if isinstance(types, tuple) else (types,)
    if isinstance(value, bool):
        return bool in types
    if isinstance(value, int) and float in types:
        return True
    return isinstance(value, types)


def check_config(kind: JobKind, config: Mapping[str, Any], job: str) -> dict[str, Any]:
    """``config`` with defaults filled in; unknown, missing or mistyped fields raise, naming ``job``."""
    unknown = sorted(set(config) - set(kind.fields))
    if unknown:
        raise ValueError(
            f"job {job!r} (kind {kind.name!r}): unknown field(s) {unknown}; fields are {sorted(kind.fields)}"
        )
    out = {}
    for name, spec in kind.fields.items():
        if name not in config:
            if spec.required:
                what = _type_name(spec.types) + (f": {spec.help}" if spec.help else "")
                raise ValueError(f"job {job!r} (kind {kind.name!r}): missing field {name!r} ({what})")
            out[name] = copy.deepcopy(spec.default)  # a job may not change the default of the next
            continue
        value = config[name]
        if not _type_ok(value, spec.types):
            raise TypeError(
                f"job {job!r} (kind {kind.name!r}): field {name!r} must be {_type_name(spec.types)}, "
                f"got {type(value).__name__} {value!r}"
            )
        if spec.check is not None and value is not None:
            try:
                value = declared_check(spec.check)(f"field {name!r}", value)
            except (TypeError, ValueError) as exc:
                raise type(exc)(f"job {job!r} (kind {kind.name!r}): {exc}") from None
        out[name] = float(value) if spec.types is float else value
    return out


def run_job(kind: str, name: str, config: dict[str, Any], folder: str, threads: int) -> dict[str, Any]:
    """Run one job in ``folder`` (absolute) with ``threads`` torch threads; never raises.

    Writes ``result.json`` (``job``, ``kind``, ``config``, ``result``, ``threads``, ``provenance``:
    tradyn version, commit and machine as the job started, ``wall_time_s`` of this attempt,
    ``earlier_attempts`` and ``cpu_time_s``: threads x wall time summed over this attempt and the
    earlier ones) on success, else ``error.json`` (``type``, ``message``, ``traceback``). An
    attempt that stops or fails appends its status, wall time and threads to ``attempts.json``
    (a killed process records nothing). Returns ``{"job", "status",
    "error"}`` with status ``"done"``, ``"failed"`` or ``"stopped"``: inside
    :func:`~tradyn_agent.infra.interrupts.stop_on_signals` (the local executor's workers), a signal
    asked the job to stop and it did at its next checkpoint (``JobInterrupted``), writing neither
    file, so a rerun resumes it; ``message`` then says where it stopped. A job that finishes
    before it checks for the stop writes its result.
    """
    import torch

    path = Path(folder)
    if (path / RESULT_FILE).is_file():  # done since the sweep was started, e.g. by a `--jobs` run
        return {"job": name, "status": "done", "error": None}
    path.mkdir(parents=True, exist_ok=True)
    (path / ERROR_FILE).unlink(missing_ok=True)
    torch.set_num_threads(threads)
    # The checkout as the job starts: the code it runs (the tree may change while it runs).
    provenance = run_metadata(machine=machine_description())
    t0 = time.perf_counter()
    try:
        result = KINDS[kind].run(config, path)  # a job that finishes keeps its result, stop or not
        record = {"job": name, "kind": kind, "config": config, "result": result, "threads": threads}
        record["provenance"] = provenance
        wall = time.perf_counter() - t0
        earlier = _earlier_attempts(path)
        cpu = wall * threads + sum(a["wall_time_s"] * a["threads"] for a in earlier)
        write_json(path / RESULT_FILE, record | {"wall_time_s": wall, "earlier_attempts": earlier, "cpu_time_s": cpu})
    except JobInterrupted as exc:
        _record_attempt(path, "stopped", time.perf_counter() - t0, threads)
        return {"job": name, "status": "stopped", "error": None, "message": exc.message}
    except Exception as exc:  # noqa: BLE001 - a failing job is recorded and must not stop the sweep
        wall = time.perf_counter() - t0
        _record_attempt(path, "failed", wall, threads)
        error = {"type": type(exc).__name__, "message": str(exc), "traceback": traceback.format_exc()}
        write_json(path / ERROR_FILE, error | {"job": name, "wall_time_s": wall})
        return {"job": name, "status": "failed", "error": error}
    return {"job": name, "status": "done", "error": None}


def _earlier_attempts(folder: Path) -> list[dict[str, Any]]:
    path = folder / ATTEMPTS_FILE
    return json.loads(path.read_text()) if path.is_file() else []


def _record_attempt(folder: Path, status: str, wall_time_s: float, threads: int) -> None:
    """Append an attempt that ended without a result to the job's ``attempts.json``."""
    attempts = _earlier_attempts(folder) + [{"status": status, "wall_time_s": wall_time_s, "threads": threads}]
    write_json(folder / ATTEMPTS_FILE, attempts)


def strip_timings(data: Any) -> Any:
    """``data`` (a loaded ``result.json``) without the :data:`TIMING_KEYS` entries, at any depth."""
    if isinstance(data, dict):
        return {k: strip_timings(v) for k, v in data.items() if k not in TIMING_KEYS}
    if isinstance(data, list):
        return [strip_timings(v) for v in data]
    return data


# ---------------------------------------------------------------------------------------------
# baseline: train an SB3 agent, stopping at each budget to evaluate the checkpoint
# ---------------------------------------------------------------------------------------------


def checkpoint_budgets(total_timesteps: int, checkpoints: int | list[int]) -> list[int]:
    """Env-step budgets at which a baseline is evaluated, ending at ``total_timesteps``.

    An int ``n`` gives ``n`` budgets halving from the total (even on a log axis): ``total / 2**k``
    for ``k = n-1 .. 0``, rounded; a list is taken as given (increasing, ending at the total).
    """
    if isinstance(checkpoints, list):
        budgets = checkpoints
        if not all(isinstance(b, int) and not isinstance(b, bool) and b >= 1 for b in budgets):
            raise ValueError(f"checkpoints must be positive integers, got {budgets!r}")
        if not budgets or budgets[-1] != total_timesteps:
            raise ValueError(f"checkpoints must end at total_timesteps ({total_timesteps}), got {budgets!r}")
    else:
        if checkpoints < 1:
            raise ValueError(f"checkpoints must be >= 1, got {checkpoints!r}")
        budgets = [round(total_timesteps / 2**k) for k in range(checkpoints - 1, -1, -1)]
    if any(b >= c for b, c in zip(budgets, budgets[1:], strict=False)) or budgets[0] < 1:
        raise ValueError(
            f"checkpoints must give strictly increasing budgets >= 1 env step, got {budgets} "
            f"for total_timesteps {total_timesteps}"
        )
    return budgets


def _check_reward_mode(config: dict[str, Any]) -> None:
    from tradyn_env.task import REWARD_MODES

    if config["reward_mode"] not in REWARD_MODES:
        raise ValueError(f"field 'reward_mode' must be one of {list(REWARD_MODES)}, got {config['reward_mode']!r}")


def _prepare_baseline(config: dict[str, Any], base_dir: Path) -> dict[str, Any]:
    from tradyn_agent.baselines import ALGOS, HYPERPARAMS, check_hyperparams
    from tradyn_env.tasks import check_split

    if config["algo"] not in ALGOS:
        raise ValueError(f"field 'algo' must be one of {list(ALGOS)}, got {config['algo']!r}")
    _check_reward_mode(config)
    check_split(config["eval_split"])
    # The hyperparameters first: a misspelt key (n_env) is named, not seen as a rollout length.
    try:
        json.dumps(config["hyperparams"])
    except TypeError as exc:
        raise TypeError(f"field 'hyperparams' must be JSON-serialisable: {exc}") from None
    try:
        check_hyperparams(config["algo"], {**HYPERPARAMS[config["algo"]], **config["hyperparams"]})
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"field 'hyperparams': {exc}") from None
    config["checkpoints"] = checkpoint_budgets(config["total_timesteps"], config["checkpoints"])
    if config["algo"] == "ppo":  # PPO trains whole rollouts: two budgets in one rollout are one checkpoint
        params = {**HYPERPARAMS["ppo"], **config["hyperparams"]}
        rollout = int(params["n_steps"]) * int(params.get("n_envs", 1))
        reached = [-(-b // rollout) * rollout for b in config["checkpoints"]]
        if len(set(reached)) < len(reached):
            raise ValueError(
                f"field 'checkpoints': PPO trains whole rollouts of {rollout} env steps, so budgets "
                f"{config['checkpoints']} reach {reached}; space them at least a rollout apart"
            )
    return config


def _keep_budget_model(train_dir: Path, prefix: str, budget: int, models: Path) -> None:
    """Copy the model ``train_baseline`` left at ``budget`` (zip, JSON record, VecNormalize
    statistics) to ``models/<budget>/``, a candidate of the checkpoint selection."""
    from tradyn_agent.baselines.training import vecnormalize_path

    target = models / str(budget)
    target.mkdir(parents=True, exist_ok=True)
    zip_path = train_dir / f"{prefix}.zip"
    for path in (zip_path, zip_path.with_suffix(".json"), vecnormalize_path(zip_path)):
        if path.is_file():
            shutil.copyfile(path, target / path.name)


def _selected(curve: list[dict[str, Any]]) -> dict[str, Any]:
    """The curve point whose tuning-split return is highest (the earliest of equal ones)."""
    return max(curve, key=lambda point: (point["selection"]["return"], -point["budget"]))


def _run_baseline(config: dict[str, Any], folder: Path) -> dict[str, Any]:
    """Train to each budget in turn (``train_baseline`` resumes from the previous one), evaluating
    every checkpoint; evaluations are kept in ``curve.json`` so a killed job resumes too.

    With ``select_tasks``, every checkpoint is also scored by its mean return on the first
    ``select_tasks`` tasks of the tuning split (rl-zoo3's EvalCallback habit of keeping the best
    model, on tasks the final evaluation never sees); the final evaluation then scores the
    checkpoint of the highest tuning return, and the last model's scores are kept beside it.
    """
    from tradyn_agent.baselines import evaluate_run, run_name, train_baseline

    algo, seed = config["algo"], config["seed"]
    prefix = run_name(algo, seed)
    train_dir, models = folder / "train", folder / "models"
    curve_path = folder / "curve.json"
    curve: list[dict] = json.loads(curve_path.read_text()) if curve_path.is_file() else []
    mode = config["reward_mode"]
    evaluation = (config["eval_tasks"], config["eval_split"], config["eval_seed"], mode)
    selecting = config["select_tasks"] is not None
    unscored = [point["budget"] for point in curve if selecting and "selection" not in point]
    if unscored:
        raise ValueError(
            f"{curve_path} holds checkpoints {unscored} evaluated without select_tasks; "
            "resume with the job's first configuration or start another out folder"
        )
    for budget in config["checkpoints"]:
        if any(point["budget"] == budget for point in curve):
            continue
        train_baseline(
            algo, budget, seed, train_dir, progress=False, hyperparams=config["hyperparams"], reward_mode=mode
        )
        point = {"budget": budget, **evaluate_run(algo, seed, train_dir, *evaluation)}
        if selecting:
            tuning = evaluate_run(algo, seed, train_dir, config["select_tasks"], "tuning", config["select_seed"], mode)
            point["selection"] = {k: tuning[k] for k in ("n_tasks", "return", "success_rate", "energy")}
            _keep_budget_model(train_dir, prefix, budget, models)
        curve.append(point)
        write_json(curve_path, curve)
    final = last = selection = None
    if config["final_tasks"] is not None:
        last = evaluate_run(algo, seed, train_dir, config["final_tasks"], *evaluation[1:])
    if selecting:
        best = _selected(curve)
        selection = {
            "split": "tuning",
            "seed": config["select_seed"],
            "n_tasks": config["select_tasks"],
            "budget": best["budget"],
            "env_steps": best["env_steps"],
            "return": best["selection"]["return"],
        }
        if config["final_tasks"] is not None:
            if best["budget"] == config["checkpoints"][-1]:  # the last model: already evaluated
                final = dict(last)
            else:
                final = evaluate_run(algo, seed, models / str(best["budget"]), config["final_tasks"], *evaluation[1:])
            final["run_env_steps"] = last["env_steps"]  # what the run spent to find it
    else:
        final = last
    trained = json.loads((train_dir / f"{prefix}.json").read_text())  # train_baseline's record
    result = {
        "algo": algo,
        "seed": seed,
        "hyperparams": trained["hyperparameters"],  # the preset with the job's entries: what trained
        "eval": {"split": config["eval_split"], "seed": config["eval_seed"]},
        "reward_mode": mode,
        "checkpoints": curve,
        "final": final,
    }
    if selecting:
        result.update(selection=selection, final_last=last)
    return result


register_kind(
    JobKind(
        "baseline",
        {
            "algo": Field(str, help="sac, ppo, td3 or sac-her"),
            "total_timesteps": Field(int, help="env steps in all", check=PositiveInt),
            "seed": Field(int, 0, help="training seed", check=NonNegInt),
            "checkpoints": Field((int, list), 8, help="number of budgets (halving from the total) or a list"),
            "eval_tasks": Field(int, 50, help="tasks each checkpoint is evaluated on", check=PositiveInt),
            "eval_split": Field(str, "test"),
            "eval_seed": Field(int, 0, help="task-set seed", check=NonNegInt),
            "final_tasks": Field(
                (int, type(None)), None, help="also evaluate the final model on this many tasks", check=PositiveInt
            ),
            "hyperparams": Field(dict, {}, help="entries replacing tradyn_agent.baselines.HYPERPARAMS[algo]"),
            "reward_mode": Field(str, "terminal", help="training reward and the scored return (the benchmark's)"),
            "select_tasks": Field(
                (int, type(None)),
                None,
                help="score every checkpoint on this many tuning tasks; the final evaluation takes the best",
                check=PositiveInt,
            ),
            "select_seed": Field(int, 0, help="tuning task-set seed of the selection", check=NonNegInt),
        },
        _run_baseline,
        _prepare_baseline,
    )
)


# ---------------------------------------------------------------------------------------------
# planning: one shard of a planning evaluation
# ---------------------------------------------------------------------------------------------

DEFAULT_MODELS = {"+T": "tradyn", "-T": "tradyn-no-lookup"}
"""The shipped model a planning job of a variant plans with when it names none (by lookup: ``+T`` / ``-T``)."""


def _planner(config: dict[str, Any]):
    from tradyn_agent.configs import get_preset

    cfg = get_preset(config["preset"])
    try:
        return dataclasses.replace(cfg, **config["planner"])
    except TypeError as exc:  # unknown PlannerConfig field
        raise ValueError(f"field 'planner': {exc}") from None


def _resolve_model(model: str, base_dir: Path) -> str:
    """A shipped model's name as it is, or a model file resolved against ``base_dir``."""
    from tradyn_agent.model.pretrained import PRETRAINED

    if model in PRETRAINED:
        return model
    path = Path(model) if Path(model).is_absolute() else base_dir / model
    if not path.is_file():
        raise ValueError(f"field 'model' must be a shipped model {sorted(PRETRAINED)} or a model file, got {model!r}")
    return str(path.resolve())


def _resolve_members(members: list[Any], base_dir: Path) -> list[str]:
    """An ensemble's members (:func:`_resolve_model` each): at least two, each once."""
    if len(members) < 2:
        raise ValueError(f"field 'model' as a list is an ensemble and needs at least 2 members, got {members!r}")
    for member in members:
        if not isinstance(member, str):
            raise TypeError(f"field 'model': an ensemble's members must be names or files (str), got {member!r}")
    resolved = [_resolve_model(m, base_dir) for m in members]
    repeated = sorted({m for m in resolved if resolved.count(m) > 1})
    if repeated:
        raise ValueError(f"field 'model': an ensemble names each member once, got {repeated} more than once")
    return resolved


def _prepare_planning(config: dict[str, Any], base_dir: Path) -> dict[str, Any]:
    from tradyn_agent.evaluation.protocols import PLANNING_VARIANTS
    from tradyn_env.tasks import check_split

    variant = config["variant"]
    if variant not in PLANNING_VARIANTS:
        raise ValueError(f"field 'variant' must be one of {list(PLANNING_VARIANTS)}, got {variant!r}")
    model = config["model"]
    weight = config["ensemble_std_weight"]
    if variant == "oracle":
        if model is not None:
            raise ValueError("field 'model' must be absent for variant 'oracle' (it plans on the true simulator)")
    elif model is None:
        config["model"] = DEFAULT_MODELS[variant[:2]]
    elif isinstance(model, str):
        config["model"] = _resolve_model(model, base_dir)
    else:
        config["model"] = _resolve_members(model, base_dir)
    if weight and not isinstance(config["model"], list):
        raise ValueError(
            f"field 'ensemble_std_weight' ({weight!r}) weighs the spread over an ensemble's members; "
            "this job plans with one model (give 'model' a list of members, or leave the weight out)"
        )
    check_split(config["split"])
    _check_reward_mode(config)
    from tradyn_agent.configs import COST_NAMES

    if config["cost"] not in COST_NAMES:
        raise ValueError(f"field 'cost' must be one of {list(COST_NAMES)}, got {config['cost']!r}")
    if config["planner_seed"] is None:
        config["planner_seed"] = config["seed"]
    tasks = config["tasks"]
    if tasks is None:
        config["tasks"] = [0, config["n_tasks"]]
    elif not (
        len(tasks) == 2
        and all(isinstance(t, int) and not isinstance(t, bool) for t in tasks)
        and 0 <= tasks[0] < tasks[1] <= config["n_tasks"]
    ):
        raise ValueError(f"field 'tasks' must be [start, stop] with 0 <= start < stop <= n_tasks, got {tasks!r}")
    _planner(config)  # refuses bad presets and overrides now
    return config


def _model_recipe_record(model: str | list[str]) -> dict[str, Any] | None:
    """The recipe a model was made from (name, sha256, env steps of its datasets), or None where
    :func:`~tradyn_agent.training.recipes.model_recipe` cannot tell; for an ensemble, its members'
    one recipe (None where they differ). Recorded so that reports need not find the model file again."""
    from tradyn_agent.training.recipes import model_recipe

    if isinstance(model, list):
        records = [_model_recipe_record(m) for m in model]
        return records[0] if all(r == records[0] for r in records) else None
    recipe = model_recipe(model)
    if recipe is None:
        return None
    return {"name": recipe.name, "sha256": recipe.sha256, "env_steps": recipe.env_steps}


def _model_seed(model: Any) -> int | list[int | None] | None:
    """The training seed a model file records (its ``seed`` metadata), None where it records none;
    for an ensemble, its members' seeds."""
    if isinstance(model, list):
        return [_model_seed(m) for m in model]
    seed = model.metadata.get("seed")
    return int(seed) if seed is not None and str(seed).isdigit() else None


def _run_planning(config: dict[str, Any], folder: Path) -> dict[str, Any]:
    from tradyn_agent.evaluation.protocols import make_tasks, model_policy_factory, oracle_factory, run_planning
    from tradyn_agent.model.pretrained import load_model

    start, stop = config["tasks"]
    taskset = make_tasks(config["n_tasks"], config["seed"], config["split"]).subset(slice(start, stop))
    planner = _planner(config)
    variant = config["variant"]
    calibrate = variant.endswith("+C")
    cost = config["cost"]
    if variant == "oracle":
        loaded = None
        factory = oracle_factory(planner, config["planner_seed"], cost)
    else:
        model = config["model"]
        loaded = [load_model(m) for m in model] if isinstance(model, list) else load_model(model)
        factory = model_policy_factory(
            loaded,
            calibrate,
            planner,
            config["planner_seed"],
            bf16=config["bf16"],
            cost=cost,
            ensemble_std_weight=config["ensemble_std_weight"],
        )
    res = run_planning(factory, taskset, calibrate, progress=False, reward_mode=config["reward_mode"])
    return {
        "variant": variant,
        "model": config["model"],
        "model_recipe": None if variant == "oracle" else _model_recipe_record(config["model"]),
        "model_seed": None if variant == "oracle" else _model_seed(loaded),
        "planner": dataclasses.asdict(planner),
        "split": config["split"],
        "seed": config["seed"],
        "task_indices": list(range(start, stop)),
        "cost": cost,
        "ensemble_std_weight": config["ensemble_std_weight"],
        "bf16": config["bf16"],
        "reward_mode": config["reward_mode"],
        "final_distance": res["final_distance"].tolist(),
        "energy": res["energy"].tolist(),
        "returns": res["returns"].tolist(),
        "evaluations_per_step": float(res["evaluations_per_step"]),
        "seconds": float(res["seconds"]),
    }


register_kind(
    JobKind(
        "planning",
        {
            "variant": Field(str, help="-T-C, -T+C, +T-C, +T+C or oracle"),
            "model": Field(
                (str, list, type(None)),
                None,
                help="shipped model name or model file (default by variant), or a list of them (an ensemble)",
            ),
            "preset": Field(str, "fast", help="planner preset"),
            "planner": Field(dict, {}, help="PlannerConfig fields replacing the preset's"),
            "split": Field(str, "test"),
            "seed": Field(int, 0, help="task-set seed", check=NonNegInt),
            "n_tasks": Field(int, 150, help="size of the task set the shard is taken from", check=PositiveInt),
            "tasks": Field((list, type(None)), None, help="[start, stop) task indices of this shard (default all)"),
            "planner_seed": Field((int, type(None)), None, help="planner seed (default: seed)"),
            "cost": Field(str, "paper", help="planning cost: paper, or reward (minus the return under reward_mode)"),
            "reward_mode": Field(
                str, "terminal", help="the env's reward (scored return; the reward cost plans for it)"
            ),
            "ensemble_std_weight": Field(
                float,
                0.0,
                help="an ensemble's cost: the members' mean + this x their std (0: the mean)",
                check=NonNegFloat,
            ),
            "bf16": Field(
                bool,
                False,
                help="bfloat16 matrix products in the model's rollouts (false: float32, the same plans on every CPU)",
            ),
        },
        _run_planning,
        _prepare_planning,
    )
)


# -- recipe: train a dynamics model by its recipe and seed --------------------------------------


def _prepare_recipe(config: dict[str, Any], base_dir: Path) -> dict[str, Any]:
    recipe = config["recipe"]
    if (base_dir / recipe).is_file():  # a recipe file next to the sweep file; else a shipped name
        config["recipe"] = str((base_dir / recipe).resolve())
    from tradyn_agent.training.recipes import load_recipe

    load_recipe(config["recipe"])  # refuses an unknown name or a bad file before anything runs
    return config


def _run_recipe(config: dict[str, Any], folder: Path) -> dict[str, Any]:
    from tradyn_agent.infra.provenance import model_fingerprint
    from tradyn_agent.model.network import TradynModel
    from tradyn_agent.training.recipes import run_recipe

    # The run folder inside the job's folder: a killed job resumes through run_recipe.
    path = run_recipe(config["recipe"], folder / "run", seed=config["seed"], progress=False)
    model = TradynModel.load(path)
    keys = ("recipe", "recipe_sha256", "seed", "train_steps", "val_pos_err_calibrated_m", "val_pos_err_uncalibrated_m")
    return {
        "model": str(path.relative_to(folder)),
        "fingerprint": model_fingerprint(model),
        **{k: model.metadata[k] for k in keys},
    }


register_kind(
    JobKind(
        "recipe",
        {
            "recipe": Field(str, help="shipped recipe name (tradyn, tradyn-no-lookup) or a recipe file"),
            "seed": Field((int, type(None)), None, help="run seed (default: the recipe's)", check=NonNegInt),
        },
        _run_recipe,
        _prepare_recipe,
    )
)


# -- tune: one worker's share of a hyperparameter study ------------------------------------------


def _prepare_tune(config: dict[str, Any], base_dir: Path) -> dict[str, Any]:
    from tradyn_agent.baselines import ALGOS
    from tradyn_agent.baselines.tuning import eval_budgets

    if config["algo"] not in ALGOS:
        raise ValueError(f"field 'algo' must be one of {list(ALGOS)}, got {config['algo']!r}")
    _check_reward_mode(config)
    eval_budgets(config["total_timesteps"], config["n_evaluations"])
    if "://" not in config["storage"]:  # a journal file: relative to the sweep file's folder
        path = Path(config["storage"])
        config["storage"] = str((path if path.is_absolute() else base_dir / path).resolve())
    if config["study"] is None:
        config["study"] = config["algo"]
    return config


def _run_tune(config: dict[str, Any], folder: Path) -> dict[str, Any]:
    from tradyn_agent.baselines.tuning import open_study, run_trials

    worker = folder.name  # the job's name: it marks the trials this job runs
    # Each worker's own sampler seed, so that workers do not draw the same random startup trials.
    seed = config["sampler_seed"] + int(hashlib.sha256(worker.encode()).hexdigest()[:8], 16) % 100_000
    n_warmup = max(config["n_evaluations"] // 3, 0)
    study = open_study(config["storage"], config["study"], seed, config["n_startup_trials"], n_warmup)
    trials = run_trials(
        config["algo"],
        study,
        config["n_trials"],
        config["total_timesteps"],
        folder,
        worker,
        n_evaluations=config["n_evaluations"],
        eval_tasks=config["eval_tasks"],
        eval_seed=config["eval_seed"],
        train_seed=config["train_seed"],
        reward_mode=config["reward_mode"],
    )
    return {"algo": config["algo"], "study": config["study"], "worker": worker, "trials": trials}


register_kind(
    JobKind(
        "tune",
        {
            "algo": Field(str, help="sac, ppo, td3 or sac-her"),
            "storage": Field(str, help="Optuna storage shared by the study's jobs: a journal file or a database URL"),
            "study": Field((str, type(None)), None, help="study name (default: algo)"),
            "n_trials": Field(int, 20, help="trials of the whole study (all its jobs together)", check=PositiveInt),
            "total_timesteps": Field(int, help="env steps per trial", check=PositiveInt),
            "n_evaluations": Field(
                int, 4, help="evenly spaced budgets each trial is scored (and may be pruned) at", check=PositiveInt
            ),
            "eval_tasks": Field(
                int, 50, help="tasks of the tuning split each score is the mean return over", check=PositiveInt
            ),
            "eval_seed": Field(int, 0, help="tuning task-set seed", check=NonNegInt),
            "train_seed": Field(int, 0, help="training seed of every trial", check=NonNegInt),
            "sampler_seed": Field(int, 0, help="TPE sampler seed (each job adds its own offset)", check=NonNegInt),
            "n_startup_trials": Field(
                int, 5, help="random trials before TPE, and before the pruner acts", check=NonNegInt
            ),
            "reward_mode": Field(str, "terminal", help="training reward and the scored return (the benchmark's)"),
        },
        _run_tune,
        _prepare_tune,
    )
)
