import argparse
import json
import sys
from pathlib import Path

from tradyn_agent.evaluation import speed as benchmarking

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "benchmarks"))


def _tiny(calls: list) -> dict:
    calls.append(1)
    return {"fast": {"ms_per_step": 104.23456, "evaluations_per_step": 2400}}


def test_benchmark_writes_json_under_out_and_no_docs(tmp_path, monkeypatch, capsys):
    calls = []
    monkeypatch.setitem(benchmarking.BENCHMARKS, "planning", lambda: _tiny(calls))
    monkeypatch.chdir(tmp_path)
    benchmarking.cmd_benchmark(argparse.Namespace(which="planning", out="results/benchmark", threads=1))
    saved = json.loads((tmp_path / "results" / "benchmark" / "benchmark.json").read_text())
    assert saved["planning"]["fast"]["ms_per_step"] == 104.23456 and saved["provenance"]["tradyn_version"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]  # the package writes no docs
    printed = capsys.readouterr().out
    assert "fast.ms_per_step" in printed and "104.2" in printed and "{" not in printed
    assert len(calls) == 1


def test_the_repository_script_writes_the_docs_sections(tmp_path, monkeypatch):
    import bench_core

    calls = []
    monkeypatch.setitem(benchmarking.BENCHMARKS, "planning", lambda: _tiny(calls))
    page = tmp_path / "performance.md"
    page.write_text("# Performance\n\nkept\n")
    bench_core.main(["planning", "--threads", "1", "--page", str(page)])
    text = page.read_text()
    assert text.startswith("# Performance\n\nkept\n") and "<!-- bench-planning:start -->" in text
    assert "`python benchmarks/bench_core.py planning`, 1 thread, commit" in text
    assert "| fast | ms_per_step | 104.2 | ms |" in text and "shipped `tradyn` (recipe `tradyn`" in text
