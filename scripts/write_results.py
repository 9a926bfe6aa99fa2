"""Turn the outputs of scripts/evaluate_all.sh (results/) into tables in docs/ and copy the figures.

    python scripts/write_results.py

Fills the markers ``<!-- results-table -->`` (docs/results.md) and ``<!-- result:* -->``
(docs/reproduce.md) with tables of the measured numbers; copies PNGs to docs/img/.
"""

import json
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
IMG = ROOT / "docs" / "img"
PAPER_FAILURES = {"-T-C": (5, 7, 112), "-T+C": (0, 0, 30), "+T-C": (5, 12, 72), "+T+C": (0, 0, 2)}


def planning_table(p: dict) -> str:
    rows = [
        "| variant | failures 10 cm | 5 cm | 1 cm | runs | mean energy | median final distance (cm) | paper (of 750) 10/5/1 cm |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for v, r in p["variants"].items():
        f = r["failures"]
        paper = "/".join(map(str, PAPER_FAILURES[v])) if v in PAPER_FAILURES else "-"
        rows.append(
            f"| {v} | {f['10cm']} | {f['5cm']} | {f['1cm']} | {r['runs']} | {r['mean_energy']:.3f} | {100 * r['median_final_distance_m']:.2f} | {paper} |"
        )
    out = "\n".join(rows)
    if "comparison" in p:
        names = list(p["comparison"])
        lines = [
            "",
            f"Pairwise energy differences (row minus column) on the {p['solved_by_all']} tasks every model variant solved "
            "(5 cm): 20 % / median / 80 % quantiles; **bold**: row uses less energy, one-sided Wilcoxon p < 0.05.",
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
                text = f"{c['q20']:.2f} / {c['median']:.2f} / {c['q80']:.2f} (p={c['p_less']:.2g})"
                cells.append(f"**{text}**" if c["p_less"] < 0.05 else text)
            lines.append(f"| {a} | " + " | ".join(cells) + " |")
        out += "\n" + "\n".join(lines)
    if "energy_vs_oracle_+T+C" in p:
        out += f"\n\nMean energy of +T+C / oracle on tasks both solved: {p['energy_vs_oracle_+T+C']:.3f}."
    per_run = {v: r["seconds_per_run"] for v, r in p["variants"].items()}
    out += (
        "\n\nWall time per variant (all tasks planned in one batch, s): "
        + ", ".join(f"{v} {s:.0f}" for v, s in per_run.items())
        + "."
    )
    return out


def prediction_table(p: dict) -> str:
    p = {v: r for v, r in p.items() if v != "provenance"}
    keys = sorted({k for r in p.values() for k in r})
    rows = ["| variant | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for v, r in p.items():
        rows.append(f"| {v} | " + " | ".join(f"{r[k]:.3f}" for k in keys) + " |")
    return "\n".join(rows)


def noise_table(p: dict) -> str:
    rows = ["| noise | level | success +T-C (5 cm) | success +T+C (5 cm) | mean energy +T+C |", "|---|---|---|---|---|"]
    for kind, levels in p.items():
        if kind == "provenance":
            continue
        for level, r in levels.items():
            rows.append(
                f"| {kind} | {level} | {r.get('+T-C', float('nan')):.2f} | {r.get('+T+C', float('nan')):.2f} | {r['mean_energy_+T+C']:.3f} |"
            )
    return "\n".join(rows)


def fill(path: Path, marker: str, body: str) -> None:
    text = path.read_text()
    start, end = f"<!-- {marker} -->", f"<!-- /{marker} -->"
    block = f"{start}\n{body}\n{end}"
    if end in text:
        text = text[: text.index(start)] + block + text[text.index(end) + len(end) :]
    elif start in text:
        text = text.replace(start, block)
    else:
        raise ValueError(f"marker {start} not found in {path}")
    path.write_text(text)


def main() -> None:
    IMG.mkdir(parents=True, exist_ok=True)
    sections = {}
    if (RESULTS / "planning" / "planning.json").exists():
        sections["planning"] = planning_table(json.loads((RESULTS / "planning" / "planning.json").read_text()))
        for name in ("planning_trajectories.png", "planning_comparison.png"):
            if (RESULTS / "planning" / name).exists():
                shutil.copy(RESULTS / "planning" / name, IMG / name)
    if (RESULTS / "prediction" / "prediction.json").exists():
        sections["prediction"] = prediction_table(json.loads((RESULTS / "prediction" / "prediction.json").read_text()))
        shutil.copy(RESULTS / "prediction" / "prediction.png", IMG / "prediction.png")
    if (RESULTS / "noise" / "noise.json").exists():
        sections["noise"] = noise_table(json.loads((RESULTS / "noise" / "noise.json").read_text()))
        if (RESULTS / "noise" / "noise.png").exists():
            shutil.copy(RESULTS / "noise" / "noise.png", IMG / "noise.png")
    for name, body in sections.items():
        fill(ROOT / "docs" / "reproduce.md", f"result:{name}", body)
    summary = "\n\n".join(f"### {name.capitalize()}\n\n{body}" for name, body in sections.items())
    fill(ROOT / "docs" / "results.md", "results-table", summary)
    print("filled:", ", ".join(sections) or "nothing (no results/)")


if __name__ == "__main__":
    main()
