"""Process-wide runtime settings: torch threads and allocator tuning for large, short-lived tensors.

A minibatch of 4096 through the SNN makes spike trains of [20, 4096, 256] floats (84 MB) and frees them
at once. glibc serves blocks that large with mmap and returns them with munmap, so every forward pays a
page fault per 4 KiB page -- more than the arithmetic on it (measured here: batch-4096 forward+backward
320 ms -> 220 ms with the tuning). Raising glibc's mmap and trim thresholds keeps such blocks in the heap
for reuse. Process-wide and harmless elsewhere: a no-op where glibc's ``mallopt`` is absent.
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3


def tune_malloc(threshold_bytes: int = 256 * 1024 * 1024) -> bool:
    """Keep blocks up to ``threshold_bytes`` in the heap; True when glibc accepted it."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        mallopt = libc.mallopt if libc is not None else None
    except (OSError, AttributeError):
        return False
    if mallopt is None:
        return False
    ok_mmap = mallopt(M_MMAP_THRESHOLD, int(threshold_bytes))
    ok_trim = mallopt(M_TRIM_THRESHOLD, int(2 * threshold_bytes))
    return bool(ok_mmap and ok_trim)


def apply_runtime(threads: int = 0, malloc: bool = True) -> None:
    """The process-wide runtime settings of a run: torch's thread count (0: leave it) and :func:`tune_malloc`."""
    import torch

    if threads:
        torch.set_num_threads(int(threads))
    if malloc:
        tune_malloc()


def device_problem(device: str) -> str | None:
    """Why torch cannot run on ``device`` here (not a device name, or its backend absent), or None."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        return "a torch device name (cpu, cuda, cuda:1, mps, ...)"
    if dev.type == "cuda" and not torch.cuda.is_available():
        return "a device this machine has: torch.cuda.is_available() is False (a CPU build of torch, or no GPU)"
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        return f"a device this machine has: {torch.cuda.device_count()} CUDA device(s)"
    if dev.type == "mps" and not torch.backends.mps.is_available():
        return "a device this machine has: torch.backends.mps.is_available() is False"
    if dev.type not in ("cpu", "cuda", "mps"):
        return "cpu, cuda[:N] or mps"
    return None
