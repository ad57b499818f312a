"""Load a memocc weights file into PyTorch as DESIGN.md section 6 says it loads.

    python3 tests/pytorch_state_dict.py WEIGHTS.safetensors

`safetensors.torch.load_file`, then `load_state_dict(strict=True)` on the modules the
names come from: `smec.write_gate` and `smec.read_gate` as
`nn.Sequential(Conv3d(2C+2, H, 1), ReLU(), Conv3d(H, 1, 3, padding=1))`, `head` as
`Conv3d(C, K+1, 1)` and `lmeb.key` as `Linear(Din, Dk)` when the file has them. Then one
forward pass of each on a random volume, to show the shapes compose. Prints what loaded;
exits non-zero (with PyTorch's own message) when anything does not fit.
"""

import sys

import torch
import torch.nn as nn
from safetensors.torch import load_file


def gate(inputs: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv3d(inputs, hidden, 1), nn.ReLU(), nn.Conv3d(hidden, 1, 3, padding=1))


def main(path: str) -> None:
    state = load_file(path)
    hidden, inputs = state["smec.write_gate.0.weight"].shape[:2]
    channels = (inputs - 2) // 2
    modules = {"smec": nn.ModuleDict({"write_gate": gate(inputs, hidden), "read_gate": gate(inputs, hidden)})}
    if "head.weight" in state:
        modules["head"] = nn.Conv3d(channels, state["head.weight"].shape[0], 1)
    if "lmeb.key.weight" in state:
        dk, din = state["lmeb.key.weight"].shape
        modules["lmeb"] = nn.ModuleDict({"key": nn.Linear(din, dk)})
    model = nn.ModuleDict(modules)
    model.load_state_dict(state, strict=True)

    volume = torch.rand(1, inputs, 6, 5, 4)
    with torch.no_grad():
        for name in ("write_gate", "read_gate"):
            out = torch.sigmoid(model["smec"][name](volume))
            assert out.shape == (1, 1, 6, 5, 4), out.shape
        if "head" in model:
            logits = model["head"](volume[:, :channels])
            assert logits.shape[1] == state["head.weight"].shape[0]
        if "lmeb" in model:
            key = model["lmeb"]["key"](torch.rand(1, din))
            assert key.shape == (1, dk)
    print(f"{path}: loaded strictly into PyTorch {torch.__version__}: C = {channels}, H = {hidden}, "
          f"{len(state)} tensors ({', '.join(sorted(modules))})")


if __name__ == "__main__":
    main(sys.argv[1])
