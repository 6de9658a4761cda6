"""What a stored result came from: package versions and the git commit of this checkout."""

from __future__ import annotations

import importlib.metadata
import platform
import subprocess
from pathlib import Path

__all__ = ["package_versions", "git_sha", "cpu_has_bf16_matmul"]

_PACKAGES = ("symreward", "numpy", "torch", "deap", "gymnasium", "sympy", "scipy")


def cpu_has_bf16_matmul() -> bool:
    """Whether this CPU has bf16 matrix instructions (AMX-BF16 or AVX512-BF16): what training
    precision "auto" resolves to (symreward.rl.fused.resolve_precision)."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((ln for ln in f if ln.startswith("flags")), "")
    except OSError:
        return False
    return any(flag in flags.split() for flag in ("amx_bf16", "avx512_bf16"))


def package_versions() -> dict[str, str]:
    """Versions of Python and the packages a result depends on (importlib.metadata), plus what
    training precision "auto" means on this machine (``auto_precision``)."""
    out = {"python": platform.python_version(),
           "auto_precision": "bf16" if cpu_has_bf16_matmul() else "fp32"}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            pass
    return out


def git_sha() -> str | None:
    """HEAD of the git checkout the package runs from, or None (not a checkout, no git)."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        done = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True, text=True, timeout=5, check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    sha = done.stdout.strip()
    return sha if done.returncode == 0 and sha else None
