"""Where training runs: `--device cpu|cuda|auto` resolved once, and CPU copies of trained modules for what
runs on the CPU whatever the device (evaluation, bundles, the overestimation study)."""
from __future__ import annotations

import copy

import torch

from moma_ac.util.errors import MomaError

CHOICES = ("auto", "cpu", "cuda")


def check(name: str) -> str:
    if name not in CHOICES and not (name.startswith("cuda:") and name[5:].isdigit()):
        raise MomaError(f"--device must be one of {', '.join(CHOICES)} (or cuda:N), got {name!r}")
    return name


def resolve(name: str) -> torch.device:
    """auto: the first CUDA device when torch sees one, else the CPU."""
    check(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise MomaError(f"--device {name}: torch sees no CUDA device (this torch build: {torch.__version__}, "
                        f"CUDA {torch.version.cuda or 'none'}); use --device cpu or auto")
    return torch.device(name)


def on_cpu(module: torch.nn.Module) -> torch.nn.Module:
    """The module itself when it is on the CPU, else a CPU copy (the training copy stays on its device)."""
    if all(p.device.type == "cpu" for p in module.parameters()):
        return module
    return copy.deepcopy(module).cpu()


def cpu_capability() -> str:
    """The instruction set torch's CPU kernels use here (e.g. AVX2, AVX512): results are bit-stable per thread count
    on one capability, not across them (float rounding differs, and chaotic episodes then diverge)."""
    return torch.backends.cpu.get_cpu_capability()


def native_bfloat16(device: torch.device) -> bool:
    """Whether bf16 matmuls run in hardware here: CUDA's own answer; on the CPU the AMX-BF16 or AVX512-BF16 flags.
    Without them torch emulates bf16 (measured on an AVX2 EPYC, `python bench/update.py`: the bf16 update at 0.4/s
    against fp32's 50/s)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    try:
        with open("/proc/cpuinfo") as f:
            flags = set(f.read().split())
    except OSError:  # not Linux: unknown, assume it is
        return True
    return bool(flags & {"amx_bf16", "avx512_bf16"})
