"""Recipe files: what a shipped model is made of, read and checked before anything runs.

A recipe is a TOML file::

    name = "tradyn"                 # the model it makes
    description = "..."
    seed = 0                        # default run seed (``tradyn train --recipe ... --seed S`` overrides)
    output = "final"                # the stage whose weights are the recipe's model

    [datasets.paper]                # DataConfig fields; seed defaults to the run seed
    n_train = 10000

    [[stages]]                      # run in order
    name = "base"
    kind = "train"                  # TrainConfig fields under [stages.config]
    data = "paper"                  # a dataset above
    init_from = ""                  # "" (random init) or an earlier stage's name
    [stages.config]
    steps = 20000

    [[stages]]
    name = "final"
    kind = "interpolate"            # (1 - alpha) * base + alpha * tuned (WiSE-FT)
    base = "base"
    tuned = "rest"
    alpha = 0.5

Training stages take their ``seed`` from the run; ``data``, ``out``, ``init_from`` and ``device``
are set by the runner, so a recipe may not set them in ``[stages.config]``.
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from tradyn_agent.configs import DataConfig, TrainConfig
from tradyn_agent.training.recipes.files import SHIPPED_RECIPES, recipe_path

STAGE_KINDS = ("train", "interpolate")
_RUNNER_FIELDS = frozenset({"data", "out", "init_from", "device", "seed"})
_TOP_KEYS = frozenset({"name", "description", "seed", "output", "datasets", "stages"})
_STAGE_KEYS = {
    "train": frozenset({"name", "kind", "data", "init_from", "weights", "config"}),
    "interpolate": frozenset({"name", "kind", "base", "tuned", "alpha"}),
}


@dataclass(frozen=True)
class TrainStage:
    """Train a model on ``data`` (a dataset name), from scratch or from stage ``init_from``."""

    name: str
    data: str
    config: dict[str, Any]
    init_from: str = ""
    weights: str = "best"
    """Which weights are the stage's output: ``"best"`` (lowest validation loss) or ``"last"``."""

    def train_config(self, data: str, out: str, seed: int, init_from: str = "", device: str = "cpu") -> TrainConfig:
        """The stage's :class:`TrainConfig` for a run (paths and seed filled in)."""
        return TrainConfig(**self.config, data=data, out=out, seed=seed, init_from=init_from, device=device)


@dataclass(frozen=True)
class InterpolateStage:
    """``(1 - alpha) * base + alpha * tuned`` of two earlier stages' weights."""

    name: str
    base: str
    tuned: str
    alpha: float


@dataclass(frozen=True)
class Recipe:
    """A parsed, checked recipe; ``sha256`` is of the file's bytes."""

    name: str
    description: str
    seed: int
    output: str
    datasets: dict[str, dict[str, Any]]
    stages: tuple[TrainStage | InterpolateStage, ...]
    text: bytes
    sha256: str
    source: str

    def stage(self, name: str) -> TrainStage | InterpolateStage:
        return next(s for s in self.stages if s.name == name)

    def data_config(self, name: str, seed: int) -> DataConfig:
        """The dataset ``name`` of a run with ``seed`` (the dataset's own ``seed`` wins if set)."""
        return DataConfig(**({"seed": seed} | self.datasets[name]))

    @property
    def env_steps(self) -> int:
        """Env steps of every dataset the recipe generates: the interaction its model learned from."""
        return sum(self.data_config(name, self.seed).env_steps for name in self.datasets)

    def train_steps(self, stage: str | None = None) -> int:
        """Optimiser steps behind a stage's weights (default: the output), summed over its ancestry."""
        s = self.stage(stage or self.output)
        if isinstance(s, InterpolateStage):
            return self.train_steps(s.base) + self.train_steps(s.tuned) - self._shared_steps(s.base, s.tuned)
        own = int(s.config.get("steps", TrainConfig.steps))
        return own + (self.train_steps(s.init_from) if s.init_from else 0)

    def _ancestry(self, name: str) -> set[str]:
        s = self.stage(name)
        if isinstance(s, InterpolateStage):
            return {name} | self._ancestry(s.base) | self._ancestry(s.tuned)
        return {name} | (self._ancestry(s.init_from) if s.init_from else set())

    def _shared_steps(self, a: str, b: str) -> int:
        shared = self._ancestry(a) & self._ancestry(b)
        return sum(
            int(self.stage(n).config.get("steps", TrainConfig.steps))
            for n in shared
            if isinstance(self.stage(n), TrainStage)
        )


def load_recipe(name_or_file: str | Path) -> Recipe:
    """Read and check a recipe (shipped name or TOML file); every error names the stage and field."""
    path = recipe_path(name_or_file)
    text = path.read_bytes()
    try:
        raw = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"recipe {str(path)!r} is not valid TOML: {exc}") from None
    return parse_recipe(raw, text, str(path))


def override_recipe(recipe: Recipe, sets: Sequence[str]) -> Recipe:
    """``recipe`` with ``KEY=VALUE`` overrides, checked as a recipe file is (``tradyn train
    --recipe R --set base.steps=200``).

    KEY is ``<stage>.<field>`` (a train stage's config field, such as ``base.steps``, or an
    interpolate stage's own field, such as ``final.alpha``), ``datasets.<name>.<field>`` or
    ``seed``. VALUE is a TOML value (``200``, ``1e-4``, ``true``, ``"text"``; a bare word is a
    string). The result is written out as TOML, so its sha256 differs from the recipe's: a model
    made from it does not match the shipped recipe (``tradyn info``), and its run folder's
    ``recipe.toml`` rebuilds it. Its description lists the overrides.
    """
    import tomli_w

    raw = tomllib.loads(recipe.text.decode("utf-8"))
    applied = []
    for item in sets:
        if not isinstance(item, str) or "=" not in item:
            raise ValueError(f"--set takes KEY=VALUE (e.g. base.steps=200), got {item!r}")
        key, text = (part.strip() for part in item.split("=", 1))
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text  # a bare word: a string
        _set_key(raw, key, value, recipe)
        applied.append(f"{key}={text}")
    raw["description"] = f"{raw.get('description', '')} (modified: {', '.join(applied)})".strip()
    text = tomli_w.dumps(raw).encode("utf-8")
    return parse_recipe(raw, text, f"{recipe.source} with --set {' '.join(applied)}")


def _set_key(raw: dict[str, Any], key: str, value: Any, recipe: Recipe) -> None:
    parts = key.split(".")
    stages = {stage.get("name"): stage for stage in raw.get("stages", [])}
    if parts == ["seed"]:
        raw["seed"] = value
    elif len(parts) == 3 and parts[0] == "datasets":
        if parts[1] not in raw.get("datasets", {}):
            raise ValueError(
                f"--set {key}: recipe {recipe.name!r} has no dataset {parts[1]!r}; its datasets are {sorted(raw.get('datasets', {}))}"
            )
        raw["datasets"][parts[1]][parts[2]] = value
    elif len(parts) == 2 and parts[0] in stages:
        stage = stages[parts[0]]
        if stage.get("kind") == "train":
            stage.setdefault("config", {})[parts[1]] = value
        else:
            stage[parts[1]] = value
    else:
        raise ValueError(
            f"--set {key}: KEY must be <stage>.<field> (stages {list(stages)}), datasets.<name>.<field> or seed"
        )


def model_recipe(model: str | Path) -> Recipe | None:
    """The recipe a model was made from, or None where it cannot be told.

    ``model`` is a shipped model's name (its recipe is the package's recipe of that name) or a
    model file: the ``recipe.toml`` that a recipe run writes beside its ``model.safetensors``, or
    else the package's recipe of the recorded name, in both cases only if its sha256 is the one in
    the file's header.
    """
    from tradyn_agent.model.modelfile import read_header

    if isinstance(model, str) and model in SHIPPED_RECIPES:
        return load_recipe(model)
    path = Path(model)
    if not path.is_file():
        return None
    header = read_header(path)
    recorded = header.get("recipe_sha256")
    candidates = [path.parent / "recipe.toml"]
    if header.get("recipe") in SHIPPED_RECIPES:
        candidates.append(recipe_path(header["recipe"]))
    for candidate in candidates:
        if candidate.is_file() and hashlib.sha256(candidate.read_bytes()).hexdigest() == recorded:
            return load_recipe(candidate)
    return None


def parse_recipe(raw: dict[str, Any], text: bytes, source: str) -> Recipe:
    """Check a recipe's parsed TOML (see the module docstring for the layout)."""
    where = f"recipe {source!r}"
    unknown = sorted(set(raw) - _TOP_KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown top-level keys {unknown}; allowed: {sorted(_TOP_KEYS)}")
    name = _get(raw, "name", str, where)
    seed = _get(raw, "seed", int, where, default=0)
    if seed < 0:
        raise ValueError(f"{where}: seed must be >= 0, got {seed}")
    datasets = _get(raw, "datasets", dict, where)
    data_fields = {f.name for f in fields(DataConfig)}
    for dname, dcfg in datasets.items():
        if not isinstance(dcfg, dict):
            raise TypeError(f"{where}: datasets.{dname} must be a table, got {dcfg!r}")
        bad = sorted(set(dcfg) - data_fields)
        if bad:
            raise ValueError(f"{where}: datasets.{dname} has unknown DataConfig fields {bad}")
        try:
            DataConfig(**({"seed": 0} | dcfg))
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"{where}: datasets.{dname}: {exc}") from None
    raw_stages = _get(raw, "stages", list, where)
    if not raw_stages:
        raise ValueError(f"{where}: needs at least one [[stages]] entry")
    stages: list[TrainStage | InterpolateStage] = []
    train_fields = {f.name for f in fields(TrainConfig)} - _RUNNER_FIELDS
    for i, st in enumerate(raw_stages):
        if not isinstance(st, dict):
            raise TypeError(f"{where}: stages[{i}] must be a table, got {st!r}")
        sname = _get(st, "name", str, f"{where}: stages[{i}]")
        at = f"{where}: stage {sname!r}"
        if sname in {s.name for s in stages}:
            raise ValueError(f"{at}: the name is used by an earlier stage")
        kind = _get(st, "kind", str, at)
        if kind not in STAGE_KINDS:
            raise ValueError(f"{at}: unknown kind {kind!r}; choose from {list(STAGE_KINDS)}")
        bad = sorted(set(st) - _STAGE_KEYS[kind])
        if bad:
            raise ValueError(f"{at}: unknown keys {bad} for a {kind} stage; allowed: {sorted(_STAGE_KEYS[kind])}")
        earlier = {s.name: s for s in stages}
        if kind == "train":
            data = _get(st, "data", str, at)
            if data not in datasets:
                raise ValueError(f"{at}: data {data!r} is not a dataset of the recipe ({sorted(datasets)})")
            init_from = _get(st, "init_from", str, at, default="")
            if init_from and init_from not in earlier:
                raise ValueError(f"{at}: init_from {init_from!r} is not an earlier stage ({sorted(earlier)})")
            weights = _get(st, "weights", str, at, default="best")
            if weights not in ("best", "last"):
                raise ValueError(f"{at}: weights must be 'best' or 'last', got {weights!r}")
            cfg = _get(st, "config", dict, at, default={})
            bad = sorted(set(cfg) - train_fields)
            if bad:
                runner = sorted(set(bad) & _RUNNER_FIELDS)
                hint = f" ({runner} are set by the runner)" if runner else ""
                raise ValueError(f"{at}: unknown TrainConfig fields {bad} in [stages.config]{hint}")
            stage = TrainStage(name=sname, data=data, config=dict(cfg), init_from=init_from, weights=weights)
            try:
                stage.train_config(data="", out="", seed=0)
            except (TypeError, ValueError) as exc:
                raise type(exc)(f"{at}: {exc}") from None
            stages.append(stage)
        else:
            base, tuned = _get(st, "base", str, at), _get(st, "tuned", str, at)
            for key, ref in (("base", base), ("tuned", tuned)):
                if ref not in earlier:
                    raise ValueError(f"{at}: {key} {ref!r} is not an earlier stage ({sorted(earlier)})")
            alpha = _get(st, "alpha", float, at)
            if not 0.0 <= alpha <= 1.0:
                raise ValueError(f"{at}: alpha must be in [0, 1], got {alpha}")
            stages.append(InterpolateStage(name=sname, base=base, tuned=tuned, alpha=alpha))
    output = _get(raw, "output", str, where, default=stages[-1].name)
    if output not in {s.name for s in stages}:
        raise ValueError(f"{where}: output {output!r} is not a stage ({[s.name for s in stages]})")
    lookups = {_lookup(s, {x.name: x for x in stages}) for s in stages}
    if len(lookups) != 1:
        raise ValueError(f"{where}: stages mix models with and without terrain lookup")
    return Recipe(
        name=name,
        description=_get(raw, "description", str, where, default=""),
        seed=seed,
        output=output,
        datasets={k: dict(v) for k, v in datasets.items()},
        stages=tuple(stages),
        text=text,
        sha256=hashlib.sha256(text).hexdigest(),
        source=source,
    )


def _lookup(stage: TrainStage | InterpolateStage, by_name: dict) -> bool:
    if isinstance(stage, InterpolateStage):
        return _lookup(by_name[stage.base], by_name)
    return bool(stage.config.get("terrain_lookup", TrainConfig.terrain_lookup))


def _get(table: dict, key: str, typ: type, where: str, default: Any = ...) -> Any:
    """``table[key]`` checked to be of ``typ`` (ints are accepted for floats, bools never for ints)."""
    if key not in table:
        if default is ...:
            raise ValueError(f"{where}: missing field {key!r}")
        return default
    value = table[key]
    ok = isinstance(value, typ) and not (typ in (int, float) and isinstance(value, bool))
    if typ is float and isinstance(value, int) and not isinstance(value, bool):
        value, ok = float(value), True
    if not ok:
        raise TypeError(f"{where}: field {key!r} must be a {typ.__name__}, got {value!r}")
    return value
