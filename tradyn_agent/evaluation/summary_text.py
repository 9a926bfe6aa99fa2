"""Planning summaries (:func:`~tradyn_agent.evaluation.protocols.summarize_planning`) as text,
for ``tradyn evaluate planning`` and ``tradyn sweep report --planning-tables``."""

from __future__ import annotations

from tradyn_agent.infra.tables import text_table


def planning_seed_lines(summary: dict) -> str:
    """The per-seed failures and energies of a :func:`~tradyn_agent.evaluation.protocols.evaluate_planning`
    summary with several model seeds, and the +T+C / oracle energy ratio, as text ("" if neither)."""
    lines = []
    seeded = [(v, s) for v, r in summary["variants"].items() if len(r["per_seed"]) > 1 for s in r["per_seed"]]
    if seeded:
        rows = [
            [
                v,
                s["model_seed"],
                "/".join(str(s["failures"][k]) for k in ("10cm", "5cm", "1cm")),
                f"{s['mean_energy']:.3f}",
            ]
            for v, s in seeded
        ]
        lines += [
            "per model seed:",
            text_table(["variant", "model seed", "failures 10/5/1 cm", "mean energy [sum u^2]"], rows),
        ]
    ratio = summary.get("energy_vs_oracle_+T+C")
    if ratio:
        low, high = ratio["ci95"]
        lines.append(
            f"+T+C / oracle energy: {ratio['ratio']:.3f} [{low:.3f}, {high:.3f}] on {ratio['n_tasks']} tasks both solve"
        )
    return "\n".join(lines)


def planning_summary_text(summary: dict) -> str:
    """A planning summary (:func:`~tradyn_agent.evaluation.protocols.summarize_planning`) as text:
    per variant its runs, failures, energy, distance and time, then :func:`planning_seed_lines`."""
    rows = [
        [v, r["runs"], f"{r['failures']['10cm']}/{r['failures']['5cm']}/{r['failures']['1cm']}"]
        + [f"{r['mean_energy']:.3f}", f"{100 * r['median_final_distance_m']:.2f}", f"{r['seconds_per_run']:.0f}"]
        for v, r in summary["variants"].items()
    ]
    headers = ["variant", "runs", "failures 10/5/1 cm", "mean energy [sum u^2]", "median distance [cm]", "time [s]"]
    extra = planning_seed_lines(summary)
    return text_table(headers, rows) + (f"\n{extra}" if extra else "")
