"""bf16 only where the hardware computes in it.

Why: torch's bf16 autocast runs on any CPU, but a CPU without bf16 instructions (AVX512-BF16 or AMX) has
no bf16 arithmetic, so oneDNN converts to fp32 and back around every operator: there training and the
decision step run many times slower in bf16 than in fp32, where a CPU with AMX runs them faster (both measured
in docs/speed.md, "bf16 is refused on this CPU"). So every bf16 setting
(`hybridnav train --bf16`, `hybridnav gbpm --bf16`, the gbpm global model's `bf16`, the stack's
`local_precision = "bf16"`) is refused where it could only lose, rather than quietly turned off: it is a
saved setting that changes the numbers, and a run should not mean one thing on one machine and another
elsewhere.
"""

from __future__ import annotations

import torch

from hybridnav.errors import HybridnavError


def native_bf16(device: torch.device) -> bool:
    """Whether `device` has bf16 arithmetic: a CUDA GPU that supports it, or a CPU with AVX512-BF16 or AMX."""
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device.type == "cpu":  # torch's own CPU feature probes (private, present in the pinned 2.13)
        probes = [getattr(torch.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
        return any(probe() for probe in probes if probe is not None)
    return False


def check_bf16(device: torch.device, setting: str) -> None:
    """Refuse `setting` (the flag or key that asked for bf16) on a device without bf16 arithmetic."""
    if native_bf16(device):
        return
    what = (
        "this CPU has no bf16 instructions (AVX512-BF16 or AMX)"
        if device.type == "cpu"
        else f"device {device} has no bf16 support"
    )
    raise HybridnavError(
        f"{setting}: {what}, so bf16 would run emulated, many times slower than fp32 "
        "(docs/speed.md); drop the bf16 setting and run in fp32"
    )
