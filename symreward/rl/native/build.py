"""Build and load the C kernels (``kernels.c``: networks, losses, Adam, AMX; ``env.c``:
CartPole; ``rollout.c``; ``rng.c``) with the system C compiler.

The library is compiled on first use with ``-O3 -march=native`` into a per-user cache
(``$SYMREWARD_CACHE`` or ``~/.cache/symreward``), keyed by the source, the flags, the compiler
and this CPU's feature flags, so a cache shared between machines never hands one CPU another's
build. Compiling takes about a second. Where no compiler is found or the build fails,
:func:`load` returns None and the trainers fall back to their torch implementation.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import warnings
from pathlib import Path

__all__ = ["load", "build_error", "cache_dir"]

# Each source with its compile flags. The network kernels use fast-math (reassociated sums,
# vectorised reductions); the environment must round exactly like gymnasium, so it is compiled
# strictly (no fast-math, no FMA contraction). Fast-math is for the compile step only: linking
# with it adds crtfastmath.o (GCC < 13 does so even for shared libraries), which would turn on
# flush-to-zero for the whole Python process.
_HERE = Path(__file__).parent
SOURCES = {
    _HERE / "kernels.c": ("-O3", "-march=native", "-ffast-math", "-std=c99", "-fPIC"),
    _HERE / "env.c": ("-O2", "-fno-fast-math", "-ffp-contract=off", "-std=c99", "-fPIC"),
    _HERE / "rollout.c": ("-O3", "-march=native", "-std=c99", "-fPIC"),
    _HERE / "rng.c": ("-O3", "-march=native", "-std=c99", "-fPIC"),
}
HEADERS = (_HERE / "common.h",)
# x86 extras, tried first and dropped if the compiler rejects them (another architecture, an old
# compiler): 512-bit vectors where the CPU has them, and the AMX intrinsics (that code only runs
# where kernels.c's amx_enable() finds the CPU and the OS ready for it).
OPTIONAL_FLAGS = {_HERE / "kernels.c": ("-mprefer-vector-width=512", "-mamx-tile", "-mamx-bf16")}

_lock = threading.Lock()
_lib: ctypes.CDLL | None = None
_error: str | None = None
_tried = False


def cache_dir() -> Path:
    root = os.environ.get("SYMREWARD_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "symreward"


def _cpu_flags() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line
    except OSError:
        pass
    import platform

    return platform.machine() + platform.processor()


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def _run(cmd: list[str], cc: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        raise RuntimeError(f"{cc} failed: {proc.stderr.strip()[-2000:]}")


def _build(cc: str) -> Path:
    version = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
    parts = [f"{src.name}\n{src.read_text()}\n{' '.join(flags)} {' '.join(OPTIONAL_FLAGS.get(src, ()))}"
             for src, flags in SOURCES.items()]
    parts += [h.read_text() for h in HEADERS]
    key = hashlib.sha256("\n".join([*parts, version, _cpu_flags()]).encode()).hexdigest()[:16]
    target = cache_dir() / "native" / f"kernels-{key}.so"
    if target.exists():
        return target
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        if not os.access(target.parent, os.W_OK):
            raise PermissionError(target.parent)
    except OSError:  # read-only home: a per-user folder in the temp dir instead
        target = Path(tempfile.gettempdir()) / f"symreward-{os.getuid()}" / "native" / target.name
        if target.exists():
            return target
        target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
    os.close(fd)
    try:
        objs = []
        for src, flags in SOURCES.items():
            obj = f"{tmp}.{src.stem}.o"
            extra = OPTIONAL_FLAGS.get(src, ())
            try:
                _run([cc, *flags, *extra, "-c", "-o", obj, str(src)], cc)
            except RuntimeError:
                if not extra:
                    raise
                _run([cc, *flags, "-c", "-o", obj, str(src)], cc)
            objs.append(obj)
        _run([cc, "-shared", "-o", tmp, *objs, "-lm"], cc)
        os.replace(tmp, target)  # atomic: concurrent builders each install a complete file
    finally:
        for leftover in (tmp, *(f"{tmp}.{src.stem}.o" for src in SOURCES)):
            if os.path.exists(leftover):
                os.unlink(leftover)
    return target


def load() -> ctypes.CDLL | None:
    """The compiled kernel library, or None (with a warning, once) if it cannot be built.

    ``SYMREWARD_NATIVE=0`` in the environment disables it.
    """
    global _lib, _error, _tried
    with _lock:
        if _tried:
            return _lib
        _tried = True
        if os.environ.get("SYMREWARD_NATIVE", "1") == "0":
            _error = "disabled by SYMREWARD_NATIVE=0"
            return None
        cc = _compiler()
        if cc is None:
            _error = "no C compiler found (set CC)"
        else:
            try:
                _lib = ctypes.CDLL(str(_build(cc)))
            except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
                _error = str(exc)
        if _lib is None:
            warnings.warn(f"symreward: fused CPU kernels unavailable ({_error}); "
                          "training uses the slower torch implementation", RuntimeWarning,
                          stacklevel=2)
        return _lib


def build_error() -> str | None:
    """Why :func:`load` returned None (None if it has not failed)."""
    return _error
