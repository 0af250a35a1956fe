"""Which floating-point type to compute in, chosen by what the hardware does natively.

bf16 is fast only where the CPU multiplies it natively (AMX or AVX512-BF16): on an Intel CPU
with AMX it ran about 6x faster than fp32, on an AVX2-only AMD EPYC torch emulates it and it
ran 7-15x slower. So `auto`, every command's default, picks bf16 only where it is native.
"""

from __future__ import annotations

import argparse
import functools
import platform
from dataclasses import dataclass
from pathlib import Path

import torch

DTYPES = ("auto", "float32", "bfloat16")
LEGACY = {"fp32": "float32", "bf16": "bfloat16"}  # what runs saved before `auto` existed
NATIVE_BF16_FLAGS = ("amx_bf16", "avx512_bf16")
DTYPE_HELP = ("auto (default): bfloat16 where the CPU has native bf16 (AMX, AVX512-BF16) or "
              "the GPU supports it, else float32; `tdu info` shows the choice")


@dataclass(frozen=True)
class CpuInfo:
    model: str                 # /proc/cpuinfo's model name
    torch_capability: str      # the vector ISA torch dispatches to: AVX2, AVX512, ...
    bf16_flags: tuple[str, ...]  # which of NATIVE_BF16_FLAGS the CPU reports

    @property
    def native_bf16(self) -> bool:
        """Either source says so: the flags, or a torch build that dispatches to AMX or BF16
        kernels (where there is no /proc/cpuinfo)."""
        return bool(self.bf16_flags) or any(k in self.torch_capability.upper()
                                            for k in ("AMX", "BF16"))


@functools.lru_cache(maxsize=1)
def cpu_info() -> CpuInfo:
    """The CPU as /proc/cpuinfo and torch see it (read once per process)."""
    model, flags = platform.processor() or platform.machine(), set()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
                break
    return CpuInfo(model=model, torch_capability=torch.backends.cpu.get_cpu_capability(),
                   bf16_flags=tuple(f for f in NATIVE_BF16_FLAGS if f in flags))


def bf16_is_native(device: str | torch.device = "cpu") -> bool:
    """Whether bf16 matmuls run in hardware on `device` (the probe `auto` asks)."""
    if torch.device(device).type == "cuda":
        return torch.cuda.is_bf16_supported()
    return cpu_info().native_bf16


def dtype_name(text: str) -> str:
    """A --dtype value: auto, float32 or bfloat16; the older fp32 and bf16 still read."""
    name = LEGACY.get(text, text)
    if name not in DTYPES:
        raise argparse.ArgumentTypeError(f"--dtype wants one of {', '.join(DTYPES)}; got {text!r}")
    return name


def resolve_dtype(name: str, device: str | torch.device = "cpu") -> torch.dtype:
    """The dtype `name` (a --dtype value, or a saved config's bf16/fp32) stands for on
    `device`."""
    name = dtype_name(name)
    if name == "auto":
        return torch.bfloat16 if bf16_is_native(device) else torch.float32
    return getattr(torch, name)


def dtype_label(dtype: torch.dtype) -> str:
    """float32, bfloat16: as --dtype spells it."""
    return str(dtype).removeprefix("torch.")


def autocast(name: str, device: str = "cpu") -> torch.autocast:
    """Training's autocast: bf16 where `name` resolves to it on `device`, else a no-op."""
    return torch.autocast(device, dtype=torch.bfloat16,
                          enabled=resolve_dtype(name, device) == torch.bfloat16)


def add_dtype_argument(parser: argparse.ArgumentParser, help: str = DTYPE_HELP) -> None:
    """--dtype auto|float32|bfloat16 (--precision, bf16 and fp32: the older spellings)."""
    parser.add_argument("--dtype", "--precision", dest="dtype", type=dtype_name, default="auto",
                        metavar="{" + ",".join(DTYPES) + "}", help=help)
