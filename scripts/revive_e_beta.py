"""Re-initialise the output layer of e_beta in a training checkpoint whose e_beta units all died.

Usage: python scripts/revive_e_beta.py runs/tradyn/last.pt

Used once on runs/tradyn (see docs/training.md): during the early phase in which the context
belief was constant across robots, every output unit of e_beta's final ReLU went dead, so beta
had no path into the GRU. Resets that layer (PyTorch's default init, seeded) and its Adam state.
"""

import sys

import torch
from torch import nn

from tradyn_agent.model import TradynModel

path = sys.argv[1]
state = torch.load(path, map_location="cpu", weights_only=True)
sd = state["model"]
torch.manual_seed(1234)
fresh = nn.Linear(sd["e_beta.2.weight"].shape[1], sd["e_beta.2.weight"].shape[0])
sd["e_beta.2.weight"] = fresh.weight.detach().clone()
sd["e_beta.2.bias"] = fresh.bias.detach().clone()
# Adam's state is indexed by the position of each parameter in model.parameters().
model = TradynModel(terrain_lookup=True)
param_names = [n for n, _ in model.named_parameters()]
for idx in (param_names.index("e_beta.2.weight"), param_names.index("e_beta.2.bias")):
    if idx in state["opt"]["state"]:
        for k in ("exp_avg", "exp_avg_sq"):
            state["opt"]["state"][idx][k].zero_()
torch.save(state, path)
print("re-initialised e_beta.2 at step", state["step"])
