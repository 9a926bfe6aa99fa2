"""Turn the outputs of scripts/evaluate_all.sh (results/) into the tables of docs/results.md.

    python scripts/write_results.py --record   # before the evaluations: commit, date, machine, models
    python scripts/write_results.py            # after them: fill the tables, copy the figures

Fills the markers ``<!-- results:planning -->``, ``<!-- results:costs -->``,
``<!-- results:prediction -->`` and ``<!-- results:noise -->`` of docs/results.md, each table under one provenance line (models and
their recipe hash, commit, preset, task split and seed, number of tasks, machine, date), and
copies the figures to docs/img/. The task set comes from the results' JSON files; commit, date,
machine and the models' identities from ``results/provenance.json`` (``--record``).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import re
import shutil
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PAPER_FAILURES = {"-T-C": (5, 7, 112), "-T+C": (0, 0, 30), "+T-C": (5, 12, 72), "+T+C": (0, 0, 2)}
SHIPPED = ("tradyn", "tradyn-no-lookup")
METRICS = {"position_m": "position (m)", "velocity_mps": "velocity (m/s)", "angle_deg": "angle (deg)"}


def record(results: Path, lookup: list[str], no_lookup: list[str]) -> Path:
    """Write ``results/provenance.json``: commit, date, machine, and the identities of the shipped
    models and of the model files evaluated instead of them (``lookup``, ``no_lookup``)."""
    from tradyn_agent.evaluation.protocols import model_fingerprint
    from tradyn_agent.infra.provenance import git_commit, machine_description, model_origin
    from tradyn_agent.model.pretrained import load_model

    models = {}
    for name in (*SHIPPED, *lookup, *no_lookup):
        model = load_model(name)
        models[name] = {"fingerprint": model_fingerprint(model), "origin": model_origin(model.metadata)}
    prov = {
        "commit": git_commit() or "unknown",
        "date": datetime.date.today().isoformat(),
        "machine": machine_description(),
        "models": models,
        "evaluated": [*(lookup or ["tradyn"]), *(no_lookup or ["tradyn-no-lookup"])],
    }
    results.mkdir(parents=True, exist_ok=True)
    path = results / "provenance.json"
    path.write_text(json.dumps(prov, indent=2) + "\n")
    return path


def read_provenance(results: Path) -> dict:
    path = results / "provenance.json"
    if not path.exists():
        raise ValueError(f"{path} is missing: run `python scripts/write_results.py --record` before the evaluations")
    return json.loads(path.read_text())


def task_set(summary: dict, where: Path) -> str:
    missing = [k for k in ("split", "seed", "n_tasks") if k not in summary]
    if missing:
        raise ValueError(f"{where} lacks {missing}: rerun it with the current `tradyn evaluate`")
    return f"task set {summary['split']} seed {summary['seed']}, {summary['n_tasks']} tasks"


def provenance_line(prov: dict, models: str, *parts: str) -> str:
    commit = prov["commit"][:12] + ("-dirty" if prov["commit"].endswith("-dirty") else "")
    fields = [f"Models: {models}", f"commit {commit}", *parts, prov["machine"], prov["date"]]
    return "*" + " · ".join(fields) + ".*"


def named_models(prov: dict, names: list[str]) -> str:
    return "; ".join(f"`{n}` ({prov['models'][n]['origin']})" for n in names)


def planning_runs(folder: Path) -> list[dict]:
    """The stored configs of the runs in ``folder/runs`` (model fingerprint, preset, bf16)."""
    configs = []
    for path in sorted((folder / "runs").glob("*.npz")):
        with np.load(path) as f:
            cfg = json.loads(str(f["config"]))
        configs.append({"variant": path.stem.rsplit("_seed", 1)[0], **cfg})
    return configs


def planning_setup(folder: Path, prov: dict) -> tuple[str, str]:
    """(models, planner) of the runs in ``folder``, named against the recorded shipped models."""
    from tradyn_agent.planning.optimizer import PRESETS

    runs = planning_runs(folder)
    by_fingerprint = {m["fingerprint"]: name for name, m in prov["models"].items()}
    models, presets, bf16 = [], set(), set()
    for r in runs:
        if "model" in r:
            name = by_fingerprint.get(r["model"])
            label = (
                f"`{name}` ({prov['models'][name]['origin']})"
                if name
                else f"model file, weights sha256 {r['model'][:12]}"
            )
            if label not in models:
                models.append(label)
            bf16.add(bool(r.get("bf16")))
        preset = r["preset"]
        presets.add(next((n for n, c in PRESETS.items() if dataclasses.asdict(c) == preset), "custom preset"))
    planner = "preset " + " / ".join(f"`{p}`" for p in sorted(presets))
    if bf16:
        planner += ", bf16" if bf16 == {True} else ", float32" if bf16 == {False} else ", bf16 and float32"
    return "; ".join(models) or "oracle only", planner


def planning_section(folder: Path, prov: dict) -> str:
    p = json.loads((folder / "planning.json").read_text())
    models, planner = planning_setup(folder, prov)
    out = [
        provenance_line(prov, models, planner, task_set(p, folder / "planning.json")),
        "",
        "| variant | failures > 10 cm | > 5 cm | > 1 cm | runs | mean energy (sum u_throttle^2) "
        "| median final distance (cm) | paper, of 750 runs: 10 / 5 / 1 cm |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for v, r in p["variants"].items():
        f = r["failures"]
        paper = " / ".join(map(str, PAPER_FAILURES[v])) if v in PAPER_FAILURES else "-"
        out.append(
            f"| {v} | {f['10cm']} | {f['5cm']} | {f['1cm']} | {r['runs']} | {r['mean_energy']:.3f} "
            f"| {100 * r['median_final_distance_m']:.2f} | {paper} |"
        )
    seeds = max((len(r.get("per_seed", [])) for r in p["variants"].values()), default=1)
    if seeds > 1:
        out += [
            "",
            f"Per model seed ({seeds} seeds; failures of each seed's {p['n_tasks']} runs):",
            "",
            "| variant | model seed | failures > 10 cm | > 5 cm | > 1 cm | mean energy | mean return |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for v, r in p["variants"].items():
            for row in r.get("per_seed", []) if len(r.get("per_seed", [])) > 1 else []:
                f = row["failures"]
                out.append(
                    f"| {v} | {row['model_seed']} | {f['10cm']} | {f['5cm']} | {f['1cm']} "
                    f"| {row['mean_energy']:.3f} | {row['mean_return']:.2f} |"
                )
    if "comparison" in p:
        names = list(p["comparison"])
        over = (
            f" with every one of the {seeds} model seeds, energies as per-task means over the seeds"
            if seeds > 1
            else ""
        )
        out += [
            "",
            f"Pairwise energy differences (row minus column) on the {p['solved_by_all']} tasks every model "
            f"variant ended within 5 cm{over}: 20 % / median / 80 % quantiles; **bold**: the row uses less "
            "energy, one-sided Wilcoxon signed-rank p < 0.05.",
            "",
            "| | " + " | ".join(names) + " |",
            "|---" * (len(names) + 1) + "|",
        ]
        for a in names:
            cells = []
            for b in names:
                if a == b:
                    cells.append("-")
                    continue
                c = p["comparison"][a][b]
                text = f"{c['q20']:.2f} / {c['median']:.2f} / {c['q80']:.2f} (p = {c['p_less']:.2g})"
                cells.append(f"**{text}**" if c["p_less"] < 0.05 else text)
            out.append(f"| {a} | " + " | ".join(cells) + " |")
    ratio = p.get("energy_vs_oracle_+T+C")
    if ratio:
        r, (lo, hi), n = ratio["ratio"], ratio["ci95"], ratio["n_tasks"]
        per_seed = ratio.get("per_seed", [])
        both = "the oracle and every model seed" if per_seed else "both"
        over = "tasks and model seeds" if per_seed else "tasks"
        out += [
            "",
            f"Mean energy of +T+C / oracle on the {n} tasks {both} ended within 5 cm: **{r:.2f}** "
            f"(bootstrap 95 % interval over {over} {lo:.2f}-{hi:.2f}).",
        ]
        if per_seed:
            seeds_text = "; ".join(
                f"seed {x['model_seed']} {x['ratio']:.2f} ({x['ci95'][0]:.2f}-{x['ci95'][1]:.2f}, {x['n_tasks']} tasks)"
                for x in per_seed
            )
            out.append(f"Per model seed, on the tasks it and the oracle solved: {seeds_text}.")
    times = ", ".join(f"{v} {r['seconds_per_run']:.0f} s" for v, r in p["variants"].items())
    out += ["", f"Wall time per variant (all tasks planned in one batch): {times}."]
    return "\n".join(out)


def prediction_section(folder: Path, prov: dict) -> str:
    p = json.loads((folder / "prediction.json").read_text())
    variants = {v: r for v, r in p.items() if isinstance(r, dict) and v != "provenance"}
    tasks = task_set(p["provenance"]["tasks"], folder / "prediction.json")
    columns = []  # (metric, horizon, key), metrics in METRICS order, horizons numerically
    for metric in METRICS:
        horizons = sorted(
            {int(m.group(1)) for r in variants.values() for k in r if (m := re.fullmatch(f"{metric}_at_(\\d+)", k))}
        )
        columns += [(metric, h, f"{metric}_at_{h}") for h in horizons]
    steps = max((h for _, h, _ in columns), default=0)
    out = [
        provenance_line(prov, named_models(prov, prov["evaluated"]), tasks, f"{steps} colored-noise actions per task"),
        "",
        "Mean open-loop prediction error after 50 / 100 / 150 steps, by quantity:",
        "",
        "| variant | " + " | ".join(f"{METRICS[m]}, {h} steps" for m, h, _ in columns) + " |",
        "|---|" + "---:|" * len(columns),
    ]
    ranged = any("range_over_seeds" in r for r in variants.values())
    if ranged:
        seeds = max(r.get("seeds", 1) for r in variants.values())
        out[2] = out[2].replace(
            ", by quantity:", f", by quantity (mean over {seeds} model seeds, their range in brackets):"
        )
    for v, r in variants.items():
        spread = r.get("range_over_seeds", {})
        cells = [
            (f"{r[k]:.3f}" + (f" ({spread[k][0]:.3f}-{spread[k][1]:.3f})" if k in spread else "")) if k in r else "-"
            for _, _, k in columns
        ]
        out.append(f"| {v} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def noise_section(folder: Path, prov: dict) -> str:
    p = json.loads((folder / "noise.json").read_text())
    rows, sets, setups = [], set(), set()
    for kind, levels in ((k, v) for k, v in p.items() if k != "provenance"):
        for level in sorted(levels, key=float):
            r = levels[level]
            run = folder / f"{kind}-{level}"
            sets.add(task_set(json.loads((run / "planning.json").read_text()), run / "planning.json"))
            train_cfg = json.loads((run / "train" / "config.json").read_text())
            init = Path(train_cfg["init_from"]).stem
            origin = f" ({prov['models'][init]['origin']})" if init in prov["models"] else ""
            setups.add(f"`{init}`{origin} fine-tuned {train_cfg['steps']} steps per level")
            _, planner = planning_setup(run, prov)
            setups.add(planner)
            rows.append(
                f"| {kind} | {level} | {100 * r.get('+T-C', float('nan')):.0f} % | "
                f"{100 * r.get('+T+C', float('nan')):.0f} % | {r['mean_energy_+T+C']:.3f} |"
            )
    models = "; ".join(sorted(s for s in setups if not s.startswith("preset")))
    planner = "; ".join(sorted(s for s in setups if s.startswith("preset")))
    out = [
        # the study's own commit: it may run at another commit than the planning and prediction runs
        provenance_line(
            {**prov, "commit": p.get("provenance", {}).get("commit") or prov["commit"]}, models, planner, *sorted(sets)
        ),
        "",
        "| noise | level | success +T-C (5 cm) | success +T+C (5 cm) | mean energy +T+C (sum u_throttle^2) |",
        "|---|---:|---:|---:|---:|",
        *rows,
    ]
    return "\n".join(out)


def costs_section(folder: Path, prov: dict) -> str:
    """+T+C and the oracle planning the paper cost and the env's reward, both under the terminal
    reward: one table from ``folder/paper`` and ``folder/reward`` (two `tradyn evaluate planning` outputs)."""
    runs = {cost: json.loads((folder / cost / "planning.json").read_text()) for cost in ("paper", "reward")}
    setups = {cost: planning_setup(folder / cost, prov) for cost in runs}
    env = {json.dumps(r["provenance"].get("env", {}), sort_keys=True) for r in runs.values()}
    if len(env) != 1 or setups["paper"] != setups["reward"]:
        raise ValueError(f"{folder}: the two cost runs differ in models, planner or env settings")
    models, planner = setups["paper"]
    settings = json.loads(env.pop())
    env_text = "env " + ", ".join(f"{k}={v}" for k, v in settings.items() if v)  # noise levels of 0 left out
    out = [
        provenance_line(prov, models, planner, task_set(runs["paper"], folder / "paper" / "planning.json"), env_text),
        "",
        "| variant | cost | failures > 10 cm | > 5 cm | > 1 cm | mean energy (sum u_throttle^2) "
        "| mean return (terminal reward) | wall time (s) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for v in ("+T+C", "oracle"):
        for cost, p in runs.items():
            r = p["variants"].get(v)
            if r is None:
                continue
            f = r["failures"]
            out.append(
                f"| {v} | `{cost}` | {f['10cm']} | {f['5cm']} | {f['1cm']} | {r['mean_energy']:.3f} "
                f"| {r['mean_return']:.3f} | {r['seconds_per_run']:.0f} |"
            )
    return "\n".join(out)


def fill(path: Path, marker: str, body: str) -> None:
    """Replace the block between ``<!-- marker -->`` and ``<!-- /marker -->`` of ``path``."""
    text = path.read_text()
    start, end = f"<!-- {marker} -->", f"<!-- /{marker} -->"
    if start not in text or end not in text:
        raise ValueError(f"markers {start} ... {end} not found in {path}")
    block = f"{start}\n{body}\n{end}"
    path.write_text(text[: text.index(start)] + block + text[text.index(end) + len(end) :])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", action="store_true", help="write results/provenance.json and exit")
    parser.add_argument("--lookup-models", nargs="*", default=[], help="with --record: lookup model files evaluated")
    parser.add_argument("--no-lookup-models", nargs="*", default=[], help="with --record: no-lookup files evaluated")
    parser.add_argument("--results", type=Path, default=ROOT / "results", help="results folder")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs", help="docs folder (results.md, img/)")
    args = parser.parse_args()
    if args.record:
        print("wrote", record(args.results, args.lookup_models, args.no_lookup_models))
        return
    prov = read_provenance(args.results)
    img = args.docs / "img"
    img.mkdir(parents=True, exist_ok=True)
    writers = {
        "planning": planning_section,
        "costs": costs_section,
        "prediction": prediction_section,
        "noise": noise_section,
    }
    figures = {
        "planning": ("planning_trajectories.png", "planning_comparison.png"),
        "prediction": ("prediction.png",),
        "noise": ("noise.png",),
        "costs": (),
    }
    filled = []
    for name, writer in writers.items():
        folder = args.results / name
        summary = folder / ("reward/planning.json" if name == "costs" else f"{name}.json")
        if not summary.exists():
            continue
        fill(args.docs / "results.md", f"results:{name}", writer(folder, prov))
        for fig in figures[name]:
            if (folder / fig).exists():
                shutil.copy(folder / fig, img / fig)
        filled.append(name)
    print("filled:", ", ".join(filled) or f"nothing (no results in {args.results})")


if __name__ == "__main__":
    main()
