"""The native LIF kernels: ``lif_kernels.c`` built once with the system C compiler and loaded with ctypes.

Why: an eager 20-step LIF layer is ~80 small torch ops, and on a CPU each costs microseconds of dispatch
-- far more than its arithmetic. The C loops do a whole layer's T steps in one call with exactly
snnTorch's float32 arithmetic (tests check bit-equality of spikes and membranes). A layer fed by spikes
adds only the weight rows of the inputs that spiked (:func:`spike_linear`), in one fixed order, so the
layer-by-layer path and the row-by-row inference kernel give the same bits; the other matmuls (the first
layer, all of the backward) stay in torch.

The library is built on first use into ``$UAV_SNN_RL_CACHE`` (default ``~/.cache/uav_snn_rl``), keyed by the
source's hash, the flags and the CPU (it is built with ``-march=native``), written to a temporary name and renamed so parallel sweep jobs never see a half-written
file. No compiler, or ``UAV_SNN_RL_NATIVE=0``: :func:`available` is False and the pure-torch path runs.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import torch

_SOURCE = Path(__file__).with_name("lif_kernels.c")
_FLAGS = ["-O3", "-std=c99", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math"]
_OPENMP = ["-fopenmp"]  # tried first; without it the kernels run on one thread
# this CPU's vector width (AVX-512 where it has it); without contraction or fast-math, vector and scalar code
# round identically, so the results do not depend on it. Tried first, then dropped if the compiler refuses.
_NATIVE = ["-march=native"]
_lib = None
_failed: str | None = None


def cache_dir() -> Path:
    return Path(os.environ.get("UAV_SNN_RL_CACHE", Path.home() / ".cache" / "uav_snn_rl"))


def _compiler() -> str | None:
    for cc in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def _cpu_id() -> str:
    """What -march=native depends on: the CPU's model and feature flags (Linux), else what platform knows."""
    try:
        with open("/proc/cpuinfo") as f:
            lines = [ln for ln in f if ln.startswith(("model name", "flags", "Features", "CPU part"))]
        return "".join(dict.fromkeys(lines))  # the first core's lines (the others repeat them)
    except OSError:
        return f"{platform.machine()} {platform.processor()}"


def _build() -> Path:
    src = _SOURCE.read_bytes()
    # the CPU is part of the key: a cache shared between machines never hands one the other's -march=native build
    key = hashlib.sha256(src + " ".join(_FLAGS + _OPENMP + _NATIVE).encode() + sys.platform.encode()
                         + _cpu_id().encode()).hexdigest()[:16]
    out = cache_dir() / f"lif_kernels_{key}.so"
    if out.exists():
        return out
    cc = _compiler()
    if cc is None:
        raise RuntimeError("no C compiler (cc, gcc or clang) found")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    try:
        for extra in (_OPENMP + _NATIVE, _OPENMP, _NATIVE, []):
            proc = subprocess.run([cc, *_FLAGS, *extra, str(_SOURCE), "-o", tmp, "-lm"], capture_output=True,
                                  text=True)
            if proc.returncode == 0:
                break
        if proc.returncode != 0:
            raise RuntimeError(f"{cc} failed: {proc.stderr.strip()[:500]}")
        os.replace(tmp, out)  # atomic: a parallel job sees the old state or the whole file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def _load():
    global _lib, _failed
    if _lib is not None or _failed is not None:
        return _lib
    if os.environ.get("UAV_SNN_RL_NATIVE", "1") == "0":
        _failed = "disabled by UAV_SNN_RL_NATIVE=0"
        return None
    try:
        lib = ctypes.CDLL(str(_build()))
    except Exception as exc:  # no compiler, read-only home, ...: fall back to the torch path
        _failed = str(exc)
        warnings.warn(f"native LIF kernels unavailable ({exc}); using the pure-torch LIF loop", stacklevel=3)
        return None
    f, i64, i32, p = ctypes.c_float, ctypes.c_int64, ctypes.c_int, ctypes.c_void_p
    lib.lif_forward.argtypes = [p, i32, i64, i64, f, f, p, p, p, i32]
    lib.lif_backward.argtypes = [p, p, i32, i64, i64, f, f, f, p, i32]
    lib.lif_final_forward.argtypes = [p, i64, i64, f, f, i32, p]
    lib.lif_final_backward.argtypes = [p, i64, i64, f, p]
    lib.spike_linear.argtypes = [p, i64, i64, p, p, i64, p, i32]
    lib.snn_event_forward.argtypes = [p, i64, i64, i64, i64, i64, p, p, p, p, f, f, i32, p, p, i32]
    lib.lif_spike_linear_forward.argtypes = [p, i64, i64, i64, f, f, p, p, i64, p, p, i32]
    lib.lif_spike_linear_backward.argtypes = [p, p, p, i64, i64, i64, i64, f, f, f, p, p, p, i32]
    for fn in (lib.lif_forward, lib.lif_backward, lib.lif_final_forward, lib.lif_final_backward,
               lib.spike_linear, lib.snn_event_forward, lib.lif_spike_linear_forward,
               lib.lif_spike_linear_backward):
        fn.restype = None
    _lib = lib
    return lib


def available() -> bool:
    return _load() is not None


def unavailable_reason() -> str | None:
    _load()
    return _failed


def supports(t: torch.Tensor) -> bool:
    """The kernels take float32 CPU tensors (others use the torch path)."""
    return t.dtype == torch.float32 and t.device.type == "cpu" and available()


def _ptr(t: torch.Tensor | None):
    return None if t is None else t.data_ptr()


def _c(t: torch.Tensor) -> torch.Tensor:
    return t if t.is_contiguous() else t.contiguous()


def _threads(values: int) -> int:
    """torch's thread count for the elementwise kernels; one thread below ~64k values (a thread's start-up
    costs more than it saves there)."""
    return max(1, min(torch.get_num_threads(), values // 65536))


def lif_forward(current: torch.Tensor, num_steps: int, beta: float, threshold: float, constant: bool,
                keep_membrane: bool):
    """Spikes ``[T, *shape]``, membranes ``[T, *shape]`` (or None) and per-value counts ``[*shape]``."""
    current = _c(current)
    shape = current.shape if constant else current.shape[1:]
    spikes = torch.empty((num_steps, *shape), dtype=torch.float32)
    mem = torch.empty_like(spikes) if keep_membrane else None
    counts = torch.empty(shape, dtype=torch.float32)
    _lib.lif_forward(_ptr(current), int(constant), num_steps, counts.numel(), beta, threshold, _ptr(spikes),
                     _ptr(mem), _ptr(counts), _threads(spikes.numel()))
    return spikes, mem, counts


def lif_backward(grad_spikes: torch.Tensor, mem: torch.Tensor, beta: float, threshold: float, slope: float,
                 constant: bool) -> torch.Tensor:
    grad_spikes = _c(grad_spikes)
    T = mem.shape[0]
    g = torch.empty(mem.shape[1:] if constant else mem.shape, dtype=torch.float32)
    _lib.lif_backward(_ptr(grad_spikes), _ptr(mem), int(constant), T, mem[0].numel(), beta, threshold, slope,
                      _ptr(g), _threads(mem.numel()))
    return g


def lif_final_forward(current: torch.Tensor, beta: float, threshold: float, reset: bool = True) -> torch.Tensor:
    """Final membrane of output heads that fire and reset, or (``reset=False``) of leaky integrators."""
    current = _c(current)
    out = torch.empty(current.shape[1:], dtype=torch.float32)
    _lib.lif_final_forward(_ptr(current), current.shape[0], out.numel(), beta, threshold, int(reset), _ptr(out))
    return out


def lif_final_backward(grad_mem: torch.Tensor, num_steps: int, beta: float) -> torch.Tensor:
    grad_mem = _c(grad_mem)
    g = torch.empty((num_steps, *grad_mem.shape), dtype=torch.float32)
    _lib.lif_final_backward(_ptr(grad_mem), num_steps, grad_mem.numel(), beta, _ptr(g))
    return g


def _synapses(weight: torch.Tensor, bias: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A linear layer's weights as the kernels read them: ``w_t [in, out]`` and the bias, contiguous. The
    caller keeps them in names: they must outlive the native call."""
    return weight.detach().t().contiguous(), _c(bias.detach())


def spike_linear(spikes: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``F.linear(spikes, weight, bias)`` for 0/1 inputs, summing only the weight rows of the inputs that
    spiked (bias first, then ascending input order: the same sum as :func:`snn_event_forward`)."""
    spikes = _c(spikes)
    K, N = spikes.shape[-1], weight.shape[0]
    M = spikes.numel() // K
    w_t, bias = _synapses(weight, bias)
    out = torch.empty((*spikes.shape[:-1], N), dtype=torch.float32)
    _lib.spike_linear(_ptr(spikes), M, K, _ptr(w_t), _ptr(bias), N, _ptr(out),
                      max(1, min(torch.get_num_threads(), M // 256)))
    return out


def snn_event_forward(current1: torch.Tensor, w2: torch.Tensor, b2: torch.Tensor, w_head: torch.Tensor,
                      b_head: torch.Tensor, num_steps: int, beta: float, threshold: float, head_reset: bool = True):
    """Row-by-row inference of a two-hidden-layer spiking body from its layer-1 current ``[B, N1]``:
    ``(head final membranes [B, H], hidden spike counts [B, 2])``, bit-equal to the layer-by-layer kernels.
    Weights in ``nn.Linear`` layout; ``head_reset=False``: leaky-integrator heads."""
    current1 = _c(current1)
    B, N1 = current1.shape
    threads = max(1, min(torch.get_num_threads(), B // 64))  # torch's thread count; small batches: one
    N2, H = w2.shape[0], w_head.shape[0]
    (w2t, b2), (wht, b_head) = _synapses(w2, b2), _synapses(w_head, b_head)
    out = torch.empty((B, H), dtype=torch.float32)
    counts = torch.empty((B, 2), dtype=torch.float32)
    _lib.snn_event_forward(_ptr(current1), B, N1, N2, H, num_steps, _ptr(w2t), _ptr(b2), _ptr(wht), _ptr(b_head),
                           beta, threshold, int(head_reset), _ptr(out), _ptr(counts), threads)
    return out, counts


class SpikeLinear(torch.autograd.Function):
    """:func:`spike_linear` with the gradient of a linear layer (the backward is dense: torch's matmuls)."""

    @staticmethod
    def forward(ctx, spikes, weight, bias):
        ctx.save_for_backward(spikes, weight)
        return spike_linear(spikes, weight, bias)

    @staticmethod
    def backward(ctx, grad_out):
        spikes, weight = ctx.saved_tensors
        g = grad_out.reshape(-1, grad_out.shape[-1])
        grad_spikes = (grad_out @ weight) if ctx.needs_input_grad[0] else None
        grad_weight = g.t() @ spikes.reshape(-1, spikes.shape[-1]) if ctx.needs_input_grad[1] else None
        grad_bias = g.sum(0) if ctx.needs_input_grad[2] else None
        return grad_spikes, grad_weight, grad_bias


GRAD_BLOCKS = 16  # lif_kernels.c: the weight gradient's split of the rows, fixed by the batch size


def _grad_blocks(batch: int) -> int:
    return min(GRAD_BLOCKS, (batch + 31) // 32)


class LIFSpikeLinear(torch.autograd.Function):
    """The first hidden layer (constant input current ``[B, N1]``) and the synapses it feeds, fused:
    ``(layer-2 currents [T, B, N2], spikes per row [B])``, the same bits as :class:`LIFLayer` then
    :func:`spike_linear`. Layer 1's spikes and membranes ([T, B, N1] each) are never stored: the backward
    recomputes them from the current, row by row."""

    @staticmethod
    def forward(ctx, current, weight, bias, num_steps, beta, threshold, slope):
        current = _c(current)
        B, N1 = current.shape
        N2 = weight.shape[0]
        w_t, b = _synapses(weight, bias)
        out = torch.empty((num_steps, B, N2), dtype=torch.float32)
        counts = torch.empty(B, dtype=torch.float32)
        _lib.lif_spike_linear_forward(_ptr(current), B, N1, num_steps, beta, threshold, _ptr(w_t), _ptr(b), N2,
                                      _ptr(out), _ptr(counts), max(1, min(torch.get_num_threads(), B // 8)))
        ctx.save_for_backward(current, weight)
        ctx.consts = (num_steps, beta, threshold, slope)
        ctx.mark_non_differentiable(counts)
        return out, counts

    @staticmethod
    def backward(ctx, grad_out, _grad_counts):
        current, weight = ctx.saved_tensors
        num_steps, beta, threshold, slope = ctx.consts
        B, N1 = current.shape
        N2 = weight.shape[0]
        grad_out = _c(grad_out)
        grad_spikes = grad_out @ weight.detach()  # [T, B, N1], torch's matmul as in SpikeLinear's backward
        grad_current = torch.empty((B, N1), dtype=torch.float32)
        grad_w_t = torch.empty((N1, N2), dtype=torch.float32)
        partials = torch.empty((GRAD_BLOCKS, N1, N2), dtype=torch.float32)
        _lib.lif_spike_linear_backward(_ptr(current), _ptr(grad_spikes), _ptr(grad_out), B, N1, N2, num_steps, beta,
                                       threshold, slope, _ptr(grad_current), _ptr(grad_w_t), _ptr(partials),
                                       max(1, min(torch.get_num_threads(), _grad_blocks(B))))
        return grad_current, grad_w_t.t(), grad_out.sum((0, 1)), None, None, None, None


class LIFLayer(torch.autograd.Function):
    """A hidden LIF layer over T steps with the fast-sigmoid surrogate; returns (spikes, counts)."""

    @staticmethod
    def forward(ctx, current, num_steps, beta, threshold, slope, constant):
        spikes, mem, counts = lif_forward(current, num_steps, beta, threshold, constant, keep_membrane=True)
        ctx.save_for_backward(mem)
        ctx.consts = (beta, threshold, slope, constant)
        ctx.mark_non_differentiable(counts)
        return spikes, counts

    @staticmethod
    def backward(ctx, grad_spikes, _grad_counts):
        (mem,) = ctx.saved_tensors
        beta, threshold, slope, constant = ctx.consts
        if grad_spikes is None:  # only the counts were used downstream
            grad_spikes = torch.zeros_like(mem)
        return lif_backward(grad_spikes, mem, beta, threshold, slope, constant), None, None, None, None, None


class LIFFinal(torch.autograd.Function):
    """An output-head LIF layer read out as its final membrane (``reset=False``: a leaky integrator)."""

    @staticmethod
    def forward(ctx, current, beta, threshold, reset=True):
        ctx.consts = (current.shape[0], beta)
        return lif_final_forward(current, beta, threshold, reset)

    @staticmethod
    def backward(ctx, grad_mem):
        # the same with or without reset: the reset carries no gradient
        num_steps, beta = ctx.consts
        return lif_final_backward(grad_mem, num_steps, beta), None, None, None
