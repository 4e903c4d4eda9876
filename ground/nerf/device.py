"""Where a NeRF trains: the torch device asked for, checked, and the rays a step it can take."""

from __future__ import annotations

import torch

__all__ = ["rays_per_step_for", "resolve_device"]


def resolve_device(name: str) -> torch.device:
    """The torch device for ``name``, with a clear error where it is not there."""
    try:
        dev = torch.device(name)
    except RuntimeError as e:
        raise ValueError(f"unknown device {name!r} (use cpu, cuda or cuda:N): {e}") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device {name!r} asked for, but this torch build sees no CUDA GPU "
                             f"(torch {torch.__version__}, CUDA {torch.version.cuda or 'not built in'})")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(f"device {name!r}: only {torch.cuda.device_count()} CUDA device(s)")
    elif dev.type != "cpu":
        raise ValueError(f"device {name!r}: the NeRF engine runs on cpu or cuda")
    return dev


def rays_per_step_for(device: torch.device, free_bytes: int | None = None) -> int:
    """Rays a training step, from the device: 4096 on a CPU (two cores: ~0.04 s a step at the
    object preset); on a GPU one ray per 256 KiB of free memory (a ray of a few hundred samples
    and its autograd buffers takes well under that), a power of two in [8192, 65536]."""
    if device.type == "cpu":
        return 4096
    if free_bytes is None:
        free_bytes, _ = torch.cuda.mem_get_info(device)
    n = max(8192, min(65536, free_bytes // (256 * 1024)))
    return 1 << (int(n).bit_length() - 1)
