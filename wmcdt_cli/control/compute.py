"""Where and in what precision a learner computes: ``train.device`` and ``train.precision``.

The world, the channel and acting stay on the CPU (one frame at a time, with the agent's CPU
generators); a learner on another device trains a mirror of the agent's model there and copies
its weights back after every update stage, so the acting model always holds the latest ones.
"""

from __future__ import annotations

import contextlib
import copy
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor, nn

DEVICES = ("auto", "cpu", "cuda")
PRECISIONS = ("fp32", "bf16")


@dataclass(frozen=True)
class Compute:
    """A resolved device and precision (``resolve_compute`` checks the names)."""

    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    precision: str = "fp32"

    @property
    def mirrored(self) -> bool:
        return self.device.type != "cpu"

    def autocast(self):
        """bf16: matrix products and their activations in bfloat16 (losses, norms and the
        optimiser stay fp32, as torch.autocast keeps them); fp32: a no-op."""
        if self.precision != "bf16":
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=torch.bfloat16)

    def tensor(self, array: np.ndarray) -> Tensor:
        return torch.from_numpy(np.ascontiguousarray(array)).to(self.device)


CPU = Compute()


def resolve_compute(device: str = "auto", precision: str = "fp32") -> Compute:
    """``auto`` is CUDA where a GPU is visible, else the CPU; ValueError names a bad choice."""
    if device not in DEVICES:
        raise ValueError(f"train.device={device!r}; choose one of {', '.join(DEVICES)}")
    if precision not in PRECISIONS:
        raise ValueError(f"train.precision={precision!r}; choose one of {', '.join(PRECISIONS)}")
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("train.device=cuda but torch sees no CUDA GPU; use train.device=auto "
                         "or cpu")
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    return Compute(torch.device(device), precision)


def learner_model(model: nn.Module, compute: Compute) -> nn.Module:
    """The model a learner trains: the agent's own on the CPU, a copy on another device."""
    return copy.deepcopy(model).to(compute.device) if compute.mirrored else model


def sync(source: nn.Module, target: nn.Module) -> None:
    """Copy every parameter and buffer of ``source`` into ``target`` (across devices)."""
    if source is not target:
        target.load_state_dict(source.state_dict())


def adam(params, lr: float, **kwargs) -> torch.optim.Adam:
    """Adam with the fused kernel: one multi-tensor kernel instead of a Python loop over
    parameters (2.9× faster per step on CPU; it rounds differently from the loop)."""
    return torch.optim.Adam(params, lr=lr, fused=True, **kwargs)


@contextlib.contextmanager
def frozen(module: nn.Module):
    """Gradients flow through ``module`` to its inputs but not into its parameters."""
    flags = [p.requires_grad for p in module.parameters()]
    module.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in zip(module.parameters(), flags, strict=True):
            p.requires_grad_(flag)


def as_numpy(x: Tensor) -> np.ndarray:
    """A learner tensor on the host in fp32 (it may be on a GPU, or bf16 under autocast)."""
    return x.detach().float().cpu().numpy()


__all__ = ["CPU", "DEVICES", "PRECISIONS", "Compute", "adam", "as_numpy", "frozen",
           "learner_model", "resolve_compute", "sync"]
