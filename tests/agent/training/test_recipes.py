import json
from pathlib import Path

import pytest
import torch

from tradyn_agent.cli import main
from tradyn_agent.model.network import TradynModel
from tradyn_agent.model.pretrained import read_model_header
from tradyn_agent.training.recipes import (
    SHIPPED_RECIPES,
    load_recipe,
    model_recipe,
    override_recipe,
    rebuild_command,
    recipe_check,
    recipe_path,
    run_recipe,
)
from tradyn_agent.training.recipes.spec import parse_recipe, tomllib
from tradyn_agent.training.train import Trainer

TINY_RECIPE_FILE = Path(__file__).resolve().parents[3] / "benchmarks" / "sweeps" / "tiny-recipe.toml"


def tiny(
    name: str = "tradyn", steps: tuple[int, int] = (12, 8), batch: int = 4, checkpoint_every: int = 4
) -> tuple[dict, bytes]:
    """The shipped recipe ``name`` at a tiny scale (same stages and settings, small data and steps)."""
    raw = tomllib.loads(recipe_path(name).read_text())
    for ds in raw["datasets"].values():
        ds.update(n_train=16, n_val=8, n_steps=60)
    for stage, n in zip((s for s in raw["stages"] if s["kind"] == "train"), steps, strict=True):
        stage["config"].update(
            steps=n, batch_size=batch, val_every=max(1, n // 2), checkpoint_every=checkpoint_every, val_size=8
        )
    return raw, json.dumps(raw, sort_keys=True).encode()


def tiny_recipe(**kw):
    raw, text = tiny(**kw)
    return parse_recipe(raw, text, "tiny")


def weights(path) -> dict[str, torch.Tensor]:
    return TradynModel.load(path).state_dict()


def assert_same_weights(a, b) -> None:
    wa, wb = weights(a), weights(b)
    assert wa.keys() == wb.keys()
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k


def test_shipped_recipes_parse():
    for name in SHIPPED_RECIPES:
        rec = load_recipe(name)
        assert rec.name == name and len(rec.sha256) == 64
        assert [s.name for s in rec.stages] == ["base", "rest", "final"] and rec.output == "final"
        base, rest = rec.stage("base"), rec.stage("rest")
        assert rec.train_steps() == base.config["steps"] + rest.config["steps"]
        assert base.config["terrain_lookup"] == (name == "tradyn")


@pytest.mark.slow
def test_recipe_runs_end_to_end_with_provenance(tmp_path, capsys):
    path = run_recipe(tiny_recipe(), tmp_path / "run", seed=3, progress=False)
    model = TradynModel.load(path)
    meta = model.metadata
    assert meta["recipe"] == "tradyn" and meta["seed"] == "3" and meta["train_steps"] == "20"
    assert len(meta["recipe_sha256"]) == 64 and len(meta["data_fingerprint"]) == 64
    assert float(meta["val_pos_err_calibrated_m"]) > 0 and meta["tradyn_version"]
    state = json.loads((tmp_path / "run" / "run.json").read_text())
    assert list(state["stages"]) == ["base", "rest", "final"] and set(state["datasets"]) == {"paper", "rest"}
    assert main(["info", str(path)]) == 0
    printed = capsys.readouterr().out
    assert "recipe_sha256" in printed and meta["recipe_sha256"] in printed
    # a rerun has nothing left to train and rewrites the same weights
    assert_same_weights(run_recipe(tiny_recipe(), tmp_path / "run", seed=3, progress=False), path)


def test_the_recipe_of_a_model_file_is_the_one_beside_it_with_its_hash(tmp_path):
    path = run_recipe(TINY_RECIPE_FILE, tmp_path / "run", progress=False)
    recipe = model_recipe(path)
    # One dataset of (12 + 6) settings x 2 trajectories x 60 steps.
    assert recipe.name == "tiny" and recipe.env_steps == 2160
    assert recipe.sha256 == read_model_header(path)["recipe_sha256"]
    assert model_recipe("tradyn").env_steps == 6_000_000  # a shipped model: the package's recipe
    elsewhere = tmp_path / "copy" / "model.safetensors"  # no recipe beside it, and not a shipped one's
    elsewhere.parent.mkdir()
    elsewhere.write_bytes(path.read_bytes())
    assert model_recipe(elsewhere) is None
    (elsewhere.parent / "recipe.toml").write_text(TINY_RECIPE_FILE.read_text() + "# edited\n")
    assert model_recipe(elsewhere) is None  # another hash
    assert model_recipe(tmp_path / "missing.safetensors") is None


@pytest.mark.slow
def test_killed_recipe_resumes_at_stage_and_step(tmp_path, monkeypatch):
    torch.set_num_threads(1)
    whole = run_recipe(tiny_recipe(), tmp_path / "whole", seed=1, progress=False)
    save = Trainer.save_checkpoint

    def killed(self):
        save(self)
        if "rest" in str(self.out) and self.step == 4:
            raise KeyboardInterrupt

    monkeypatch.setattr(Trainer, "save_checkpoint", killed)
    with pytest.raises(KeyboardInterrupt):
        run_recipe(tiny_recipe(), tmp_path / "cut", seed=1, progress=False)
    assert list(json.loads((tmp_path / "cut" / "run.json").read_text())["stages"]) == ["base"]
    monkeypatch.setattr(Trainer, "save_checkpoint", save)
    assert_same_weights(run_recipe(tiny_recipe(), tmp_path / "cut", seed=1, progress=False), whole)


@pytest.mark.slow
def test_a_run_resumed_under_other_code_names_every_commit(tmp_path, monkeypatch):
    import tradyn_agent.training.recipes.runner as runner

    torch.set_num_threads(1)
    save = Trainer.save_checkpoint

    def killed(self):
        save(self)
        if "rest" in str(self.out) and self.step == 4:
            raise KeyboardInterrupt

    monkeypatch.setattr(runner, "git_commit", lambda: "aaaa111")
    monkeypatch.setattr(Trainer, "save_checkpoint", killed)
    with pytest.raises(KeyboardInterrupt):
        run_recipe(tiny_recipe(), tmp_path / "run", seed=1, progress=False)
    monkeypatch.setattr(Trainer, "save_checkpoint", save)
    monkeypatch.setattr(runner, "git_commit", lambda: "bbbb222")
    meta = TradynModel.load(run_recipe(tiny_recipe(), tmp_path / "run", seed=1, progress=False)).metadata
    assert meta["git_commit"] == "aaaa111 bbbb222" and meta["torch_threads"] == "1"
    invocations = json.loads((tmp_path / "run" / "run.json").read_text())["invocations"]
    assert [i["git_commit"] for i in invocations] == ["aaaa111", "bbbb222"]


@pytest.mark.slow
def test_a_run_without_its_data_files_regenerates_them_and_checks_their_fingerprint(tmp_path):
    torch.set_num_threads(1)
    rec = tiny_recipe(steps=(2, 2))
    whole = run_recipe(rec, tmp_path / "whole", seed=1, progress=False)
    run = tmp_path / "run"
    run_recipe(rec, run, seed=1, progress=False)
    (run / "model.safetensors").unlink()
    for f in (run / "data").glob("*.npz"):
        f.unlink()
    assert_same_weights(run_recipe(rec, run, seed=1, progress=False), whole)
    state = json.loads((run / "run.json").read_text())
    state["datasets"]["paper"]["fingerprint"] = "0" * 64
    (run / "run.json").write_text(json.dumps(state))
    (run / "data" / "paper.npz").unlink()
    with pytest.raises(ValueError, match=r"dataset 'paper' of .* differs .* recorded 000000000000"):
        run_recipe(rec, run, seed=1, progress=False)
    assert not (run / "data" / "paper.npz").exists()


@pytest.mark.slow
def test_first_200_steps_are_reproducible(tmp_path):
    torch.set_num_threads(1)
    rec = tiny_recipe(steps=(200, 1), batch=2, checkpoint_every=100)
    runs = []
    for k in range(2):
        run_recipe(rec, tmp_path / f"r{k}", seed=0, progress=False)
        runs.append(tmp_path / f"r{k}" / "stages" / "base" / "last.safetensors")
    assert_same_weights(*runs)


@pytest.mark.slow
def test_a_folder_of_another_recipe_or_seed_is_refused(tmp_path):
    run_recipe(tiny_recipe(steps=(2, 2)), tmp_path / "run", seed=0, progress=False)
    with pytest.raises(ValueError, match="seed 0, not 'tradyn'.*seed 1"):
        run_recipe(tiny_recipe(steps=(2, 2)), tmp_path / "run", seed=1, progress=False)
    with pytest.raises(ValueError, match="holds a run of recipe"):
        run_recipe(tiny_recipe(steps=(2, 3)), tmp_path / "run", seed=0, progress=False)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x.txt").write_text("x")
    with pytest.raises(ValueError, match="not empty"):
        run_recipe(tiny_recipe(steps=(2, 2)), tmp_path / "other", progress=False)


@pytest.mark.parametrize(
    ("edit", "error", "match"),
    [
        (lambda r: r["stages"][0].update(kind="finetune"), ValueError, "stage 'base': unknown kind 'finetune'"),
        (lambda r: r["stages"][0].pop("data"), ValueError, "stage 'base': missing field 'data'"),
        (lambda r: r["stages"][0].update(data=3), TypeError, "stage 'base': field 'data' must be a str"),
        (lambda r: r["stages"][0]["config"].update(stepz=3), ValueError, r"stage 'base': unknown TrainConfig.*stepz"),
        (lambda r: r["stages"][0]["config"].update(seed=3), ValueError, r"\['seed'\] are set by the runner"),
        (lambda r: r["stages"][0]["config"].update(steps=0), ValueError, "stage 'base': steps must be a positive"),
        (lambda r: r["stages"][1].update(init_from="final"), ValueError, "stage 'rest': init_from 'final'"),
        (lambda r: r["stages"][1].update(data="nope"), ValueError, "stage 'rest': data 'nope' is not a dataset"),
        (lambda r: r["stages"][2].update(alpha=1.5), ValueError, "stage 'final': alpha must be in"),
        (lambda r: r["stages"][2].update(alpha="x"), TypeError, "stage 'final': field 'alpha' must be a float"),
        (lambda r: r["datasets"]["rest"].update(n_trains=3), ValueError, r"datasets.rest has unknown.*n_trains"),
        (lambda r: r["datasets"]["rest"].update(n_train=-3), ValueError, "datasets.rest: n_train"),
        (lambda r: r["stages"][1]["config"].update(terrain_lookup=False), ValueError, "mix models"),
        (lambda r: r.update(output="nope"), ValueError, "output 'nope' is not a stage"),
        (lambda r: r.update(extra=1), ValueError, r"unknown top-level keys \['extra'\]"),
        (lambda r: r.update(seed=True), TypeError, "field 'seed' must be a int"),
    ],
)
def test_bad_recipes_name_the_stage_and_field(edit, error, match):
    raw, text = tiny()
    edit(raw)
    with pytest.raises(error, match=match):
        parse_recipe(raw, text, "tiny")


def test_recipe_files_and_names(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="neither a shipped recipe"):
        load_recipe("nope")
    with pytest.raises(ValueError, match="is a folder"):
        load_recipe(tmp_path)
    bad = tmp_path / "bad.toml"
    bad.write_text("name = ")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_recipe(bad)
    assert main(["train", "--recipe", "tradyn", "--steps", "5"]) == 2
    assert "drop --steps" in capsys.readouterr().err


def test_set_overrides_fields_and_changes_the_hash(tmp_path, capsys, monkeypatch):
    shipped = load_recipe("tradyn")
    changed = override_recipe(shipped, ["base.steps=200", "datasets.paper.n_train=100", "final.alpha=0.3", "seed=4"])
    assert changed.stage("base").config["steps"] == 200 and changed.datasets["paper"]["n_train"] == 100
    assert changed.stage("final").alpha == 0.3 and changed.seed == 4 and changed.sha256 != shipped.sha256
    assert changed.train_steps() == 200 + shipped.stage("rest").config["steps"]
    assert changed.description.endswith(
        "(modified: base.steps=200, datasets.paper.n_train=100, final.alpha=0.3, seed=4)"
    )
    assert override_recipe(shipped, []).stage("base").config == shipped.stage("base").config
    with pytest.raises(ValueError, match=r"unknown TrainConfig fields \['stepz'\]"):
        override_recipe(shipped, ["base.stepz=3"])
    with pytest.raises(ValueError, match=r"KEY must be <stage>.<field> \(stages \['base', 'rest', 'final'\]\)"):
        override_recipe(shipped, ["bogus.steps=3"])
    with pytest.raises(ValueError, match="has no dataset 'other'"):
        override_recipe(shipped, ["datasets.other.n_train=3"])
    with pytest.raises(ValueError, match="takes KEY=VALUE"):
        override_recipe(shipped, ["base.steps"])
    # On the CLI: the run's recipe.toml is the modified recipe, found again from the model file.
    monkeypatch.chdir(tmp_path)
    assert main(["train", "--recipe", str(TINY_RECIPE_FILE), "--set", "tuned.steps=1", "--quiet"]) == 0
    (folder,) = (tmp_path / "runs").iterdir()
    recipe = model_recipe(folder / "model.safetensors")
    assert folder.name == f"recipe-tiny-{recipe.sha256[:12]}" and recipe.stage("tuned").config["steps"] == 1
    assert main(["train", "--set", "base.steps=3"]) == 2 and "needs --recipe" in capsys.readouterr().err


def test_rebuild_command_and_recipe_check_from_a_header():
    header = read_model_header("tradyn")
    assert rebuild_command(header) == "tradyn train --recipe tradyn --seed 0 --threads 1"
    assert (
        recipe_check(header)
        == f"matches: the package's recipe tradyn has the recorded sha256 {header['recipe_sha256'][:12]}"
    )
    now = load_recipe("tradyn").sha256[:12]
    assert recipe_check(header | {"recipe_sha256": "ab" * 32}) == (
        f"differs: the package's recipe tradyn has sha256 {now}, the model records abababababab; "
        "the rebuild command trains on the package's recipe"
    )
    own = header | {"recipe": "tiny", "seed": "3", "torch_threads": "1 2"}  # resumed with another thread count
    assert rebuild_command(own) == "tradyn train --recipe RECIPE.toml --seed 3"
    assert recipe_check(own).startswith("recipe 'tiny' does not ship with this package")
    assert rebuild_command({}) is None and recipe_check({}) == "no recipe recorded"
