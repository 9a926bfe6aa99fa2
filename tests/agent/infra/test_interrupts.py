import csv
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import torch

from tradyn_agent.cli import main
from tradyn_agent.infra.interrupts import (
    JobInterrupted,
    exit_code,
    raise_if_stopped,
    resume_command,
    stop_on_signals,
    stop_requested,
)
from tradyn_agent.model.network import TradynModel
from tradyn_agent.training.train import TrainConfig, Trainer

CLI = [sys.executable, "-m", "tradyn_agent.cli"]
ENV = os.environ | {"OMP_NUM_THREADS": "1", "PYTHONPATH": os.getcwd()}


def test_a_signal_sets_the_flag_and_handlers_come_back():
    before = signal.getsignal(signal.SIGINT)
    with stop_on_signals():
        assert not stop_requested()
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)
        assert stop_requested()
        with stop_on_signals():  # nested: the same request
            assert stop_requested()
        with pytest.raises(JobInterrupted) as exc:
            raise_if_stopped("stopped after item 3")
        assert exc.value.exit_code == 130 and exc.value.message == "stopped after item 3"
    assert signal.getsignal(signal.SIGINT) is before
    assert not stop_requested()


def test_a_second_signal_stops_at_once():
    with stop_on_signals(), pytest.raises(KeyboardInterrupt, match="second SIGTERM"):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)


def test_exit_codes_and_resume_command():
    assert exit_code(signal.SIGINT) == 130 and exit_code(signal.SIGTERM) == 143
    cmd = resume_command(["train", "--out", "my runs/a"], add=["--resume"])
    assert cmd == "tradyn train --out 'my runs/a' --resume"
    assert resume_command(["train", "--resume"], add=["--resume"]) == "tradyn train --resume"


def _train_args(data, out, steps):
    return [
        *CLI,
        "train",
        "--data",
        str(data),
        "--out",
        str(out),
        "--steps",
        str(steps),
        "--batch-size",
        "4",
        "--val-every",
        "100000",
        "--checkpoint-every",
        "100000",
        "--threads",
        "1",
        "--quiet",
    ]


def _weights(path):
    return TradynModel.load(path).state_dict()


def test_sigterm_stops_training_after_a_checkpoint(tiny_dataset, tmp_path):
    cfg = TrainConfig(out=str(tmp_path / "run"), steps=100_000, batch_size=4, window=20, max_context=10)
    trainer = Trainer(cfg, tiny_dataset)  # the handlers are in place only inside run()
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGTERM))
    with pytest.raises(JobInterrupted) as exc:
        timer.start()
        trainer.run(progress=False)
    assert exc.value.exit_code == 143
    step = int(torch.load(tmp_path / "run" / "last.pt", weights_only=True)["step"])
    assert step >= 1 and f"training stopped at step {step} of 100000" in exc.value.message


@pytest.mark.slow
def test_interrupted_training_checkpoints_and_resumes_exactly(tmp_path, capsys):
    sig = signal.SIGINT
    data = tmp_path / "d.npz"
    assert (
        main(["generate-data", "--out", str(data), "--n-train", "12", "--n-val", "4", "--n-steps", "60", "--quiet"])
        == 0
    )
    run = tmp_path / "run"
    proc = subprocess.Popen(_train_args(data, run, 100_000), env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while not (run / "log.csv").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(1.0)  # some steps into the loop
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    out, err = out.decode(), err.decode()
    assert proc.returncode == exit_code(sig), err
    assert "Traceback" not in out + err
    lines = [line for line in (out + err).splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith("tradyn train: training stopped at step ")
    assert lines[0].endswith(" --resume") and "resume with: python -m tradyn_agent.cli train --data" in lines[0]

    # the checkpoint holds the last finished step: the one logged last and named in the message
    state = torch.load(run / "last.pt", weights_only=True)
    step = int(state["step"])
    assert f"step {step} of 100000" in lines[0]
    logged = [int(r["step"]) for r in csv.DictReader(open(run / "log.csv"))]
    assert step >= 1 and logged == list(range(1, step + 1))

    # resuming reaches the weights of an uninterrupted run, bit for bit (1 thread, same seed)
    target = step + 3
    resume = _train_args(data, run, target)[len(CLI) :] + ["--resume"]
    assert main(resume) == 0
    assert main(_train_args(data, tmp_path / "straight", target)[len(CLI) :]) == 0
    a, b = _weights(run / "last.safetensors"), _weights(tmp_path / "straight" / "last.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)

    # a resume with nothing left to do says so
    capsys.readouterr()
    assert main(resume) == 0
    assert f"nothing left to do: the run in {run} is at step {target}" in capsys.readouterr().out
