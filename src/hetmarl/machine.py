"""What machine this is, for every benchmark and report: the CPU, its cores, torch's CPU
capability, whether it computes bf16 natively, and how fast it multiplies matrices right now.

Hardware-dependent choices (``train.precision=auto``) read ``bf16_native``; benchmarks print
``describe()`` and ``product_rates`` so that each figure comes with the machine class it was
measured on (a Xeon with AMX-BF16, an AMD EPYC with AVX-512 BF16 or with AVX2 only, a GPU).
"""

from __future__ import annotations

import platform
import time
from pathlib import Path

import torch

from hetmarl.threads import torch_threads, usable_cores


def cpu_name() -> str:
    """The CPU's model name and architecture, e.g. ``AMD EPYC (x86_64)``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} ({platform.machine()})"
    except OSError:
        pass
    return platform.processor() or platform.machine()


def bf16_native(device: torch.device) -> bool:
    """Whether ``device`` computes bf16 natively (CUDA's bf16, or a CPU with AVX-512 BF16 or AMX).
    Elsewhere autocast emulates it, which is slower than float32."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    cpu = torch.cpu
    checks = (getattr(cpu, "_is_avx512_bf16_supported", None), getattr(cpu, "_is_amx_tile_supported", None))
    return any(check is not None and check() for check in checks)


def describe() -> str:
    """One line: CPU, usable cores, torch's CPU capability and bf16 support."""
    cpu = torch.device("cpu")
    return (
        f"{cpu_name()}, {usable_cores()} cores, torch {torch.__version__} CPU capability "
        f"{torch.backends.cpu.get_cpu_capability()}, bf16 {'native' if bf16_native(cpu) else 'emulated'}"
    )


def seconds_per_call(fn, *args: torch.Tensor, calls: int = 50) -> float:
    """Mean wall time of ``fn(*args)`` over ``calls`` calls, after 5 untimed ones."""
    for _ in range(5):
        fn(*args)
    t = time.perf_counter()
    for _ in range(calls):
        fn(*args)
    return (time.perf_counter() - t) / calls


def product_rates(rows: int, width: int, threads: int) -> tuple[float, float]:
    """GFLOP/s of ``[rows, width] x [width, width]`` products on ``threads`` threads right now, in
    float32 and in bf16: the compute a step of that shape can reach, to read its time against."""
    rates = []
    with torch_threads(threads):
        for dtype in (torch.float32, torch.bfloat16):
            a, b = torch.randn(rows, width, dtype=dtype), torch.randn(width, width, dtype=dtype)
            rates.append(2 * rows * width * width / seconds_per_call(torch.matmul, a, b) / 1e9)
    return rates[0], rates[1]
