"""What the CPU offers INT8 inference: a warning where the INT8 file is the slower one.

onnxruntime's CPU INT8 kernels pay on x86 only with a dot-product instruction for 8-bit integers
(VNNI: ``avx512_vnni`` or ``avx_vnni``; AMX as well). Without it the shipped INT8 file measured 1.28x
*slower* than fp32 (AMD EPYC, AVX2: 87.4 against 68.5 ms, README "Measured on another CPU"), where
with it INT8 halves the time (onnxruntime's issues #6695 and #6977 report little or no gain on
non-VNNI CPUs). Written here rather than taken from py-cpuinfo: one read of ``/proc/cpuinfo`` is
all it needs.
"""

from __future__ import annotations

import platform
from pathlib import Path

__all__ = ["INT8_DOT_FLAGS", "cpu_flags", "int8_is_slow_here"]

INT8_DOT_FLAGS = frozenset({"avx512_vnni", "avx_vnni", "amx_int8"})


def cpu_flags(cpuinfo: str) -> set[str]:
    """The x86 feature flags of a ``/proc/cpuinfo`` text (the first processor's ``flags`` line)."""
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            return set(value.split())
    return set()


def int8_is_slow_here(cpuinfo_path: Path = Path("/proc/cpuinfo"), machine: str | None = None) -> bool:
    """True on an x86 CPU known to lack VNNI; False elsewhere or where the flags cannot be read (no guess)."""
    if (machine or platform.machine()).lower() not in {"x86_64", "amd64"}:
        return False
    try:
        flags = cpu_flags(cpuinfo_path.read_text())
    except OSError:
        return False
    return bool(flags) and not flags & INT8_DOT_FLAGS
