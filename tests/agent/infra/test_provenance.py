import hashlib
import json
import os
import re

import torch
from conftest import shipped
from safetensors import safe_open
from safetensors.torch import save_file

from tradyn_agent import load_pretrained
from tradyn_agent.evaluation.protocols import evaluate_prediction
from tradyn_agent.infra.provenance import (
    describe_file,
    describe_model,
    machine_description,
    model_fingerprint,
    model_origin,
    package_version,
    run_metadata,
    short_commit,
)
from tradyn_agent.infra.tables import text_table
from tradyn_agent.model.network import TradynModel
from tradyn_env.tasks import make_tasks


def test_a_loaded_model_names_its_file_and_hash(tmp_path):
    path = TradynModel().save(tmp_path / "mine.safetensors")
    rec = describe_model(TradynModel.load(path))
    assert rec["name"] == "mine" and rec["file"] == str(path)
    assert rec["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest() == describe_file(path)["sha256"]
    assert rec["fingerprint"] == model_fingerprint(TradynModel.load(path)) and "recipe_sha256" not in rec
    assert describe_model(load_pretrained("tradyn"))["name"] == "tradyn"


def test_an_in_memory_model_and_an_ensemble(tmp_path):
    model = TradynModel()
    rec = describe_model(model)
    assert rec["name"] == "in-memory" and rec["file"] is None and len(rec["fingerprint"]) == 64
    ens = describe_model([model, model])
    assert [m["fingerprint"] for m in ens["ensemble"]] == [rec["fingerprint"]] * 2


def test_the_recipe_hash_comes_from_the_file_metadata(tmp_path):
    path = TradynModel().save(tmp_path / "a.safetensors")
    with safe_open(str(path), framework="pt") as f:
        meta, tensors = f.metadata(), {k: f.get_tensor(k) for k in f.keys()}
    save_file(tensors, str(tmp_path / "b.safetensors"), metadata=meta | {"recipe_sha256": "ab" * 32})
    assert describe_model(TradynModel.load(tmp_path / "b.safetensors"))["recipe_sha256"] == "ab" * 32


def test_model_origin_names_recipe_hash_and_seed():
    meta = {"recipe": "tradyn", "recipe_sha256": "fa12400fc2a2" + "0" * 52, "seed": "3"}
    assert model_origin(meta) == "recipe `tradyn` sha256 fa12400fc2a2, seed 3"
    assert model_origin({}) == "weights without recipe metadata"


def test_one_version_for_package_metadata_and_provenance():
    from importlib import metadata

    import tradyn_env

    assert package_version() == tradyn_env.__version__ == metadata.version("tradyn")


def test_run_metadata_records_tasks_preset_and_version():
    ts = make_tasks(2, 5, "tuning")
    meta = run_metadata({"lookup": [TradynModel()]}, ts, "fast", horizon_steps=10)
    assert meta["tasks"] == {"split": "tuning", "seed": 5, "n_tasks": 2}
    assert meta["preset"]["name"] == "fast" and meta["preset"]["horizon"] > 0
    assert meta["tradyn_version"] and meta["horizon_steps"] == 10
    assert meta["models"]["lookup"][0]["name"] == "in-memory"
    json.dumps(meta)


def test_model_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        path = TradynModel().save(tmp_path / "m.safetensors")
        other = tmp_path / "x.txt"
        other.write_text("x")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == other.stat().st_mode & 0o777 == 0o644


def test_prediction_json_records_its_provenance(tmp_path):
    models = {"lookup": [shipped("tradyn")], "no-lookup": [shipped("tradyn-no-lookup")]}
    evaluate_prediction(models, tmp_path, n_tasks=2, horizon=5, seed=3)
    prov = json.loads((tmp_path / "prediction.json").read_text())["provenance"]
    assert prov["tasks"] == {"split": "test", "seed": 3, "n_tasks": 2}
    assert [m["name"] for m in prov["models"]["lookup"]] == ["tradyn"]
    assert len(prov["models"]["no-lookup"][0]["sha256"]) == 64


def test_text_table_aligns_columns():
    table = text_table(["name", "value [cm]"], [["a", "1.00"], ["long name", "12.50"]])
    assert table.splitlines() == [
        "name       value [cm]",
        "---------  ----------",
        "a                1.00",
        "long name       12.50",
    ]


def test_machine_description_names_cores_cpu_and_gpu():
    text = machine_description()
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    assert re.fullmatch(rf"{os.cpu_count()}-core CPU \(.+\), {re.escape(gpu)}", text), text
    assert "unknown" not in text or not os.path.exists("/proc/cpuinfo")


def test_short_commit_keeps_dirty_and_names_unknown():
    assert short_commit("0123456789abcdef" * 2 + "01234567") == "0123456"
    assert short_commit("0123456789abcdef" * 2 + "01234567-dirty") == "0123456-dirty"
    assert short_commit("unknown") == "unknown" and short_commit("") == "unknown"
