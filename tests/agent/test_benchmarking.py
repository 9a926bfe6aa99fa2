import argparse
import json

from tradyn_agent import benchmarking


def test_benchmark_writes_json_under_out_and_docs_only_when_asked(tmp_path, monkeypatch, capsys):
    calls = []

    def tiny() -> dict:
        calls.append(1)
        return {"fast": {"ms_per_step": 104.23456, "evaluations_per_step": 2400}}

    monkeypatch.setitem(benchmarking.BENCHMARKS, "planning", tiny)
    monkeypatch.chdir(tmp_path)
    args = argparse.Namespace(which="planning", out="results/benchmark", write=None, write_docs=False, threads=1)
    benchmarking.cmd_benchmark(args)
    saved = json.loads((tmp_path / "results" / "benchmark" / "benchmark.json").read_text())
    assert saved["planning"]["fast"]["ms_per_step"] == 104.23456 and saved["provenance"]["tradyn_version"]
    assert not (tmp_path / "docs").exists()
    printed = capsys.readouterr().out
    assert "fast.ms_per_step" in printed and "104.2" in printed and "{" not in printed
    benchmarking.cmd_benchmark(argparse.Namespace(which="planning", out="r", write=None, write_docs=True, threads=1))
    assert "<!-- bench-planning:start -->" in (tmp_path / "docs" / "performance.md").read_text()
    assert len(calls) == 2
