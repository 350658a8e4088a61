"""The minibatch loss in the form ``train.precision`` and ``train.compile`` ask for, and the
check that this machine can build it.

bf16 runs the update's forward pass under autocast (``ppo.update.ppo_loss``'s ``autocast``); the
loss, the gradients and Adam's state stay float32. ``torch.compile`` compiles the loss once per
run, every minibatch having the same size.
"""

from __future__ import annotations

import functools
import os
import shutil

import torch

from hetmarl.errors import HetmarlError
from hetmarl.machine import bf16_native
from hetmarl.ppo.update import LossFn, ppo_loss


def resolved_precision(precision: str, device: torch.device) -> str:
    """``train.precision`` as the update runs it on ``device``: fp32 or bf16 (auto: bf16 where
    the device computes it natively; emulated bf16 is slower than float32)."""
    if precision != "auto":
        return precision
    return "bf16" if bf16_native(device) else "fp32"


def make_loss_fn(precision: str, compile: bool, device: torch.device) -> LossFn:
    """``ppo_loss`` in bf16 or float32 (``resolved_precision``), compiled when ``compile`` is set."""
    bf16 = resolved_precision(precision, device) == "bf16"
    loss: LossFn = functools.partial(ppo_loss, autocast=torch.bfloat16) if bf16 else ppo_loss
    if not compile:
        return loss
    if device.type == "cpu":
        check_cpp_compiler()
    compiled = torch.compile(loss, dynamic=False)  # every minibatch of a run has the same size

    def compiled_loss(model, mb, cfg, kl_coeff):
        # A Python float would be a constant of the compiled graph, recompiled whenever the adaptive
        # KL coefficient changes; as a tensor it is an input.
        coeff = kl_coeff if isinstance(kl_coeff, torch.Tensor) else torch.tensor(kl_coeff, dtype=torch.float32, device=mb.obs.device)
        return compiled(model, mb, cfg, coeff)

    return compiled_loss


def check_cpp_compiler() -> None:
    """torch.compile's CPU backend builds C++ kernels. Without a compiler it fails in the first
    minibatch, after the run has started; say so when the trainer is built instead."""
    from torch._inductor import config as inductor

    names = [c for c in inductor.cpp.cxx if c]  # the ones inductor tries (CXX, else g++ / clang++)
    if os.environ.get("TORCH_INDUCTOR_INSTALL_GXX") or any(shutil.which(c) for c in names):
        return
    tried = " or ".join(repr(c) for c in names)
    raise HetmarlError(
        f"train.compile=true on CPU needs a C++ compiler and {tried} is not on PATH: install one, set CXX, or use train.compile=false"
    )
