"""Build ``lif_kernels.c`` with the system C compiler, cache it, load it with ctypes, its signatures checked.

The library is built on first use into ``$UAV_SNN_RL_CACHE`` (default ``~/.cache/uav_snn_rl``) under a key of
the source's hash, the flags, the compiler and the CPU (``-march=native`` code is only valid on the CPU that
built it), written to a temporary name and renamed, so parallel sweep jobs never load a half-written file.
``UAV_SNN_RL_NATIVE=0``, or no compiler: :func:`available` is False and the callers run the pure-torch path.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

SOURCE = Path(__file__).with_name("lif_kernels.c")
# required: C99 for restrict; no contraction into fused multiply-adds and no fast-math, so every operation
# rounds as the torch loop's float32 ops do (and vector code as scalar code: the bits do not depend on -march)
_FLAGS = ["-O3", "-std=c99", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math"]
# optional, each kept only if the compiler accepts it: threads (Apple's clang has no OpenMP: one thread) and
# this CPU's vector width (AVX-512 where it has it; some compilers, e.g. older clang on arm, refuse it)
_OPTIONAL = ["-fopenmp", "-march=native"]

POINTER = _P = ctypes.c_void_p
_I32, _I64, _F = ctypes.c_int, ctypes.c_int64, ctypes.c_float
# The one ctypes view of the C functions (all return void): a float* is _P, int is _I32, int64_t is _I64.
# check_signatures compares it with the prototypes parsed from the source before the library is used, so a
# mismatch is an error at load, never a call that corrupts memory.
SIGNATURES = {
    "lif_forward": [_P, _I32, _I64, _I64, _F, _F, _P, _P, _P, _I32],
    "lif_backward": [_P, _P, _I32, _I64, _I64, _F, _F, _F, _P, _I32],
    "lif_final_forward": [_P, _I64, _I64, _F, _F, _I32, _P],
    "lif_final_backward": [_P, _I64, _I64, _F, _P],
    "spike_linear": [_P, _I64, _I64, _P, _P, _I64, _P, _I32],
    "snn_event_forward": [_P, _I64, _I64, _I64, _I64, _I64, _P, _P, _P, _P, _F, _F, _I32, _P, _P, _I32],
    "lif_spike_linear_forward": [_P, _I64, _I64, _I64, _F, _F, _P, _P, _I64, _P, _P, _I32],
    "lif_spike_linear_backward": [_P, _P, _P, _I64, _I64, _I64, _I64, _F, _F, _F, _P, _P, _I32],
    "snn_train_backward": [_P, _P, *[_I64] * 5, _P, _P, _P, _P, _F, _F, _F, _P, _P, _P, _P, _P, _I32],
    "snn_event_forward_state": [_P, _P, _P, _P, *[_I64] * 5, _P, _P, _P, _P, _F, _F, _I32, _P, _P, _P, _P, _I32],
    "snn_train_backward_state": [*[_P] * 6, *[_I64] * 5, *[_P] * 4, _F, _F, _F, *[_P] * 8, _I32],
    "snn_memory_forward": [*[_P] * 8, *[_I64] * 5, *[_P] * 4, *[_F] * 5, _I32, *[_P] * 6, _I32],
    "snn_memory_backward": [*[_P] * 14, *[_I64] * 5, *[_P] * 4, *[_F] * 6, *[_P] * 12, _I32],
}
_C_TYPES = {"int": _I32, "int64_t": _I64, "float": _F}
# an exported function: a definition starting a line with its return type (static helpers start "static")
_PROTOTYPE = re.compile(r"^(void|int|int64_t|float|double)\s+(\w+)\(([^)]*)\)\s*\{", re.MULTILINE)

_lib: ctypes.CDLL | None = None
_failed: str | None = None


def c_signatures(source: str) -> dict[str, list | None]:
    """The exported functions of the C source and their ctypes argument types (None: not expressible)."""
    found = {}
    for ret, name, params in _PROTOTYPE.findall(source):
        args = [
            _P if "*" in p else _C_TYPES.get(p.split()[-2] if len(p.split()) > 1 else "") for p in params.split(",")
        ]
        found[name] = args if ret == "void" and None not in args else None
    return found


def check_signatures(source: str, table: dict[str, list]) -> None:
    found = c_signatures(source)
    bad = sorted(name for name in found.keys() | table.keys() if found.get(name) != table.get(name))
    if bad:
        raise RuntimeError(f"native.SIGNATURES and {SOURCE.name} disagree on {bad}: update the table")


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


def _compile(cc: str, flags: list[str], source: Path, out: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [cc, *_FLAGS, *flags, str(source), "-o", out, "-lm"], capture_output=True, text=True, check=False
    )


def _accepted(cc: str, flag: str, workdir: Path) -> bool:
    """Whether the compiler builds (and links) a one-line library with this flag."""
    with tempfile.TemporaryDirectory(dir=workdir) as d:
        probe = Path(d, "probe.c")
        probe.write_text("int uav_probe(void) { return 0; }\n")
        return _compile(cc, [flag], probe, str(Path(d, "probe.so"))).returncode == 0


def build() -> Path:
    """The cached library, built first if missing. All optional flags are tried at once (one compile on the
    usual path); if that fails, each is probed alone and the build is retried with those accepted."""
    cc = _compiler()
    key = hashlib.sha256(
        b"\0".join(s.encode() for s in [*_FLAGS, *_OPTIONAL, str(cc), sys.platform, _cpu_id()]) + SOURCE.read_bytes()
    ).hexdigest()[:16]
    out = cache_dir() / f"lif_kernels_{key}.so"
    if out.exists():
        return out
    if cc is None:
        raise RuntimeError("no C compiler (cc, gcc or clang) found")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    try:
        proc = _compile(cc, _OPTIONAL, SOURCE, tmp)
        if proc.returncode != 0:
            proc = _compile(cc, [f for f in _OPTIONAL if _accepted(cc, f, out.parent)], SOURCE, tmp)
        if proc.returncode != 0:
            raise RuntimeError(f"{cc} failed: {proc.stderr.strip()[:500]}")
        os.replace(tmp, out)  # atomic: a parallel job sees the old state or the whole file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def load() -> ctypes.CDLL | None:
    """The library with its signatures set, or None (the reason in :func:`unavailable_reason`)."""
    global _lib, _failed
    if _lib is not None or _failed is not None:
        return _lib
    if os.environ.get("UAV_SNN_RL_NATIVE", "1") == "0":
        _failed = "disabled by UAV_SNN_RL_NATIVE=0"
        return None
    check_signatures(SOURCE.read_text(), SIGNATURES)  # outside the try: a stale table is a bug, not a fallback
    try:
        lib = ctypes.CDLL(str(build()))
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:  # no compiler, read-only home, ...
        _failed = str(exc)
        warnings.warn(f"native LIF kernels unavailable ({exc}); using the pure-torch LIF loop", stacklevel=3)
        return None
    for name, argtypes in SIGNATURES.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = argtypes, None
    _lib = lib
    return lib


def available() -> bool:
    return load() is not None


def unavailable_reason() -> str | None:
    load()
    return _failed
