import json
import re
import subprocess
import sys

import numpy as np
import pytest
from conftest import shipped

from tradyn_agent.cli import build_parser, main
from tradyn_agent.evaluation.summary_text import planning_seed_lines

COMMANDS = [
    [],
    ["generate-data"],
    ["train"],
    ["evaluate"],
    ["evaluate", "prediction"],
    ["evaluate", "planning"],
    ["evaluate", "noise"],
    ["interpolate"],
    ["demo"],
    ["benchmark"],
    ["baselines"],
]


@pytest.mark.parametrize("cmd", COMMANDS, ids=lambda c: " ".join(c) or "tradyn")
def test_help_everywhere(cmd, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*cmd, "--help"])
    assert exc.value.code == 0
    assert "usage: tradyn" in capsys.readouterr().out


def test_generate_and_train_and_resume(tmp_path, capsys):
    data = tmp_path / "d.npz"
    assert (
        main(["generate-data", "--out", str(data), "--n-train", "12", "--n-val", "4", "--n-steps", "60", "--quiet"])
        == 0
    )
    run = tmp_path / "run"
    args = [
        "train",
        "--data",
        str(data),
        "--out",
        str(run),
        "--steps",
        "3",
        "--batch-size",
        "4",
        "--val-every",
        "3",
        "--quiet",
    ]
    assert main(args) == 0
    assert (run / "best.safetensors").exists()
    # rerunning without --resume is a one-line error that names the fix
    assert main(args) == 2
    assert "--resume" in capsys.readouterr().err
    assert main([*args[:-3], "--steps", "4", "--val-every", "2", "--quiet", "--resume"]) == 0
    capsys.readouterr()
    # a resume with nothing left says so (CLI advice names the flag)
    assert main([*args[:-3], "--steps", "2", "--val-every", "2", "--quiet", "--resume"]) == 0
    out = capsys.readouterr().out
    assert "nothing left to do" in out and "at step 4" in out and "--steps" in out
    best, mixed = run / "best.safetensors", tmp_path / "mixed.safetensors"
    assert main(["interpolate", "--base", str(best), "--tuned", str(best), "--out", str(mixed)]) == 0
    assert mixed.exists()
    assert main(["interpolate", "--base", str(best), "--tuned", str(best), "--alpha", "2", "--out", str(mixed)]) == 2
    assert "alpha" in capsys.readouterr().err


def test_errors_are_one_line(tmp_path):
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "tradyn_agent.cli",
            "train",
            "--data",
            str(tmp_path / "missing.npz"),
            "--out",
            str(tmp_path / "r"),
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "generate-data" in lines[0]


TORCH_COMMANDS = [
    (["generate-data"], "free cores"),
    (["train"], "free cores"),
    (["evaluate", "prediction"], "free cores"),
    (["evaluate", "planning"], "free cores"),
    (["evaluate", "noise"], "free cores"),
    (["interpolate"], "free cores"),
    (["demo"], "free cores"),
    (["benchmark"], "free cores"),
    (["baselines", "train"], "free cores"),
    (["baselines", "evaluate"], "free cores"),
]


@pytest.mark.parametrize("cmd,default", TORCH_COMMANDS, ids=lambda c: " ".join(c) if isinstance(c, list) else "")
def test_every_torch_command_takes_threads_with_its_default_shown(cmd, default, capsys):
    with pytest.raises(SystemExit):
        main([*cmd, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    # argparse: "--threads THREADS torch CPU threads (...)"; tyro: "--threads {None}|INT torch CPU threads (...)"
    assert re.search(r"--threads (THREADS|\{None\}\|INT) torch CPU threads \(", text) and default in text


def test_unavailable_device_is_one_line(tmp_path, capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is available here")
    assert main(["train", "--device", "cuda", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'cuda' is not available" in err[0]


def test_demo_model_and_terrain_arguments(tmp_path):
    from tradyn_env import builtin_terrain

    png = tmp_path / "map.png"
    builtin_terrain(3).to_png(png)
    args = build_parser().parse_args(["demo", "--model", "tradyn, runs/a.safetensors", "--terrain", str(png)])
    assert args.model == ["tradyn", "runs/a.safetensors"]
    assert np.array_equal(args.terrain.rgb, builtin_terrain(3).rgb)
    assert (
        build_parser().parse_args(["demo", "--model", "tradyn-no-lookup", "--terrain", "7"]).model == "tradyn-no-lookup"
    )


def test_demo_refuses_an_unknown_model(capsys):
    assert main(["demo", "--model", "tradyn-ensembel", "--out", "unused"]) == 2
    err = capsys.readouterr().err
    assert "neither a shipped model" in err and "tradyn, tradyn-no-lookup" in err


def test_bad_arguments_are_rejected(capsys):
    assert main(["generate-data", "--n-train", "-3"]) == 2
    assert "n_train must be a positive integer, got -3" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["demo", "--terrain", "mars"])


def test_a_terrain_image_that_needs_conversion_gets_the_cli_remedy(tmp_path, capsys):
    from PIL import Image

    from tradyn_env import builtin_terrain

    jpeg = tmp_path / "map.jpg"
    Image.fromarray(builtin_terrain(0).rgb).save(jpeg)
    with pytest.raises(SystemExit):
        main(["demo", "--terrain", str(jpeg)])
    err = capsys.readouterr().err
    assert "JPEG is lossy" in err and "pass allow_conversion" not in err  # the command has no such flag
    fix = f"Terrain.from_png({str(jpeg)!r}, allow_conversion=True).to_png({str(tmp_path / 'map-rgb8.png')!r})"
    assert fix in err
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\n" + b"not a png" * 10)
    with pytest.raises(SystemExit):
        main(["demo", "--terrain", str(broken)])
    err = capsys.readouterr().err
    assert "cannot read terrain image" in err and "allow_conversion" not in err


@pytest.mark.slow
def test_planning_with_an_ensemble_of_files(tmp_path, capsys):
    from conftest import perturbed

    files = [str(shipped("tradyn").save(tmp_path / "a.safetensors"))]
    files.append(str(perturbed(shipped("tradyn")).save(tmp_path / "b.safetensors")))
    out = tmp_path / "p"
    args = ["evaluate", "planning", "--ensemble", "--tasks", "1", "--variants=+T+C", "--out", str(out), "--quiet"]
    assert main([*args, "--lookup-models", *files]) == 0
    assert "+T+C" in capsys.readouterr().out and (out / "planning.json").exists()
    assert main(args) == 2
    assert "--ensemble needs the members' files" in capsys.readouterr().err


def test_planning_takes_an_ensemble_std_weight(capsys):
    args = build_parser().parse_args(["evaluate", "planning", "--ensemble", "--ensemble-std-weight", "1.5"])
    assert (
        args.ensemble_std_weight == 1.5 and build_parser().parse_args(["evaluate", "planning"]).ensemble_std_weight == 0
    )
    with pytest.raises(SystemExit):
        build_parser().parse_args(["evaluate", "planning", "--ensemble-std-weight", "-1"])
    assert "--ensemble-std-weight" in capsys.readouterr().err


def test_planning_prints_a_row_per_model_seed_and_the_oracle_ratio():
    def seed(i, energy):
        return {"model_seed": i, "failures": {"10cm": 0, "5cm": i, "1cm": 2 * i}, "mean_energy": energy}

    summary = {
        "variants": {"+T+C": {"per_seed": [seed(0, 0.5), seed(1, 0.625)]}, "oracle": {"per_seed": [seed(0, 0.4)]}},
        "energy_vs_oracle_+T+C": {"ratio": 1.2, "ci95": [1.1, 1.3], "n_tasks": 140},
    }
    lines = planning_seed_lines(summary).splitlines()
    assert lines[0] == "per model seed:"
    assert [line.split() for line in lines[3:5]] == [["+T+C", "0", "0/0/0", "0.500"], ["+T+C", "1", "0/1/2", "0.625"]]
    assert lines[5] == "+T+C / oracle energy: 1.200 [1.100, 1.300] on 140 tasks both solve"
    one = {"variants": {"+T+C": {"per_seed": [seed(0, 0.5)]}}}
    assert planning_seed_lines(one) == ""


def test_planning_variants_are_a_comma_list(capsys):
    with pytest.raises(SystemExit):
        main(["evaluate", "planning", "--variants=+T+C,+T"])
    assert "unknown variants ['+T']" in capsys.readouterr().err


def test_generate_planned_data(tmp_path, capsys):
    from tradyn_agent.training.data import load_dataset

    data = tmp_path / "p.npz"
    args = ["generate-data", "--out", str(data), "--n-train", "4", "--n-val", "1", "--n-steps", "20", "--quiet"]
    assert main([*args, "--planned-fraction", "1", "--planned-perturbation", "0.1"]) == 0
    ds = load_dataset(data)
    assert ds.metadata["planned_fraction"] == 1.0 and ds.metadata["planned_perturbation"] == 0.1
    assert np.all(ds.train.obs[:, :, 0, 2] == 0)  # planned trajectories start from rest
    assert main([*args, "--planned-fraction", "2"]) == 2  # refused by DataConfig, in its words
    assert "planned_fraction must be in [0, 1], got 2.0" in capsys.readouterr().err


def test_merge_data(tmp_path, capsys):
    from tradyn_agent.training.data import load_dataset

    parts = []
    for seed in (1, 2):
        parts.append(str(tmp_path / f"d{seed}.npz"))
        args = ["generate-data", "--out", parts[-1], "--n-train", "2", "--n-val", "1", "--n-steps", "10"]
        assert main([*args, "--seed", str(seed), "--quiet"]) == 0
    out = tmp_path / "m.npz"
    assert main(["merge-data", *parts, "--repeat", "1", "4", "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    merged = load_dataset(out)
    assert len(merged.train) == 2 + 2 * 4 and len(merged.val) == 2
    assert main(["merge-data", *parts, "--repeat", "1", "--out", str(out)]) != 0
    assert "got 1 repeats for 2 datasets" in capsys.readouterr().err


def test_nonneg_int_names_the_bad_value():
    import argparse

    from tradyn_agent.infra.argtypes import nonneg_int

    assert nonneg_int("8") == 8 and nonneg_int("0") == 0
    with pytest.raises(argparse.ArgumentTypeError, match="-1"):
        nonneg_int("-1")
    with pytest.raises(argparse.ArgumentTypeError, match="'x'"):
        nonneg_int("x")


def test_evaluate_takes_a_split(capsys):
    assert build_parser().parse_args(["evaluate", "planning", "--split", "tuning"]).split == "tuning"
    assert build_parser().parse_args(["evaluate", "prediction"]).split == "test"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["evaluate", "planning", "--split", "train"])
    assert "invalid choice: 'train'" in capsys.readouterr().err


def test_prediction_prints_a_table_with_units(tmp_path, capsys):
    args = ["evaluate", "prediction", "--tasks", "2", "--horizon", "50", "--out", str(tmp_path), "--threads", "1"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "mean prediction error on 2 tasks (test split, seed 0)" in out
    header = out.splitlines()[1]
    assert "position [cm] at 50 steps" in header and "velocity [m/s]" in header and "heading [deg]" in header
    assert "+T+C" in out and "{" not in out


def test_train_and_data_options_are_the_configs_fields(capsys):
    from dataclasses import fields

    from tradyn_agent.cli.configured import parse
    from tradyn_agent.configs import DataConfig, TrainConfig

    for command, cls, own in [("generate-data", DataConfig, ()), ("train", TrainConfig, ("out", "seed", "device"))]:
        parsed = parse(command, []).config
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = capsys.readouterr().out
        for f in fields(cls):
            assert getattr(parsed, f.name) == getattr(cls(), f.name), (command, f.name)  # the config's default
            flag = ("--no-" if f.default is True else "--") + f.name.replace("_", "-")
            assert re.search(rf"{flag}\b", text), (command, flag)  # every field is an option (own: the command's)
        for name in own:
            assert f"--{name}" in text
    options = parse("train", ["--no-terrain-lookup", "--lr-final", "1e-5", "--set", "a.b=1", "--set", "c.d=2"])
    assert options.config.terrain_lookup is False and options.config.lr_final == 1e-5
    assert options.set == ("a.b=1", "c.d=2")
    assert parse("generate-data", ["--terrains", "3", "4"]).config.terrains == (3, 4)


def test_the_cli_refuses_what_the_configs_refuse_in_the_same_words(capsys):
    from tradyn_agent.cli.configured import parse
    from tradyn_agent.configs import DataConfig, TrainConfig
    from tradyn_env.checks import field_checks

    assert parse("generate-data", ["--n-val", "0"]).config.n_val == 0
    DataConfig(n_val=0)  # both accept a dataset without validation settings
    for command, cls, flag, field, bad in [
        ("generate-data", DataConfig, "--n-train", "n_train", "0"),
        ("generate-data", DataConfig, "--rest-fraction", "rest_fraction", "1.5"),
        ("train", TrainConfig, "--steps", "steps", "0"),
        ("train", TrainConfig, "--kl-warmup-start", "kl_warmup_start", "2"),
    ]:
        assert field in field_checks(cls)
        with pytest.raises(ValueError) as info:
            cls(**{field: field_checks(cls)[field].kind(bad)})
        assert main([command, flag, bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"tradyn {command}: error: {info.value}"]


def test_a_bad_option_text_is_a_parse_error_that_names_it(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--steps", "many"])
    assert exc.value.code == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "--steps" in err and "'many'" in err
    with pytest.raises(SystemExit):
        main(["generate-data", "--n-trian", "3"])
    assert "--n-train" in capsys.readouterr().err  # tyro suggests the option meant


def test_info_reads_the_header_without_torch():
    code = (
        "import sys\n"
        "from tradyn_agent.cli import main\n"
        "assert main(['info', 'tradyn']) == 0\n"
        "print('torch loaded' if 'torch' in sys.modules else 'no torch')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    *rows, loaded = res.stdout.strip().splitlines()
    assert loaded == "no torch"
    info = dict(row.split(None, 1) for row in rows)
    assert info["config.terrain_lookup"] == "True" and info["recipe"] == "tradyn" and info["seed"] == "0"
    assert info["rebuild"] == "tradyn train --recipe tradyn --seed 0 --threads 1"
    assert info["recipe_check"].startswith("matches: the package's recipe tradyn has the recorded sha256")


def test_sweep_status_and_the_option_defaults_load_no_torch(tmp_path):
    out = tmp_path / "out"
    (out / "jobs" / "a").mkdir(parents=True)
    (out / "sweep.json").write_text(json.dumps({"jobs": [{"name": "a", "kind": "planning", "config": {}}]}))
    code = (
        "import sys\n"
        "from tradyn_agent.cli import main\n"
        "try:\n"
        f"    main(['sweep', 'status', {str(out)!r}])\n"
        "except SystemExit as exc:\n"
        "    assert exc.code == 1  # one pending job\n"
        "import tradyn_agent.configs\n"
        "print('torch loaded' if 'torch' in sys.modules else 'no torch')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1] == "no torch" and "0 done, 0 failed, 1 pending of 1 jobs" in res.stdout


def test_info_of_a_file_without_recipe_metadata(tmp_path, capsys):
    path = shipped("tradyn-no-lookup").save(tmp_path / "plain.safetensors", metadata={})
    assert main(["info", str(path)]) == 0
    info = dict(row.split(None, 1) for row in capsys.readouterr().out.strip().splitlines())
    assert info["config.terrain_lookup"] == "False"
    assert info["provenance"] == "none recorded (the file has no recipe metadata)"
    assert info["rebuild"] == "no command: the file records no recipe"
    assert info["recipe_check"] == "no recipe recorded"
    assert main(["info", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
