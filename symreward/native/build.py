"""Build and load the C kernels (``kernels.c``: networks, losses, Adam, AMX; ``env.c``:
CartPole; ``classic.c``: MountainCar, Acrobot; ``rollout.c``; ``rng.c``; ``abi.c``: the struct
layouts) with the system C compiler.

The library is compiled on first use with ``-O3 -march=native`` into a per-user cache
(``$SYMREWARD_CACHE`` or ``~/.cache/symreward``, or ``$TMPDIR/symreward-<uid>`` where that cannot
be created or written), keyed by the source, the flags, the compiler and this CPU's feature
flags, so a cache shared between machines never hands one CPU another's build. Compiling takes a
few seconds (the AMX code is compiled only on a CPU with AMX tiles, where it can run). Where no
compiler is found or the build fails, :func:`load` returns None and the trainers fall back to
their torch implementation. ``$SYMREWARD_NATIVE_CFLAGS`` adds compiler options (a sanitizer,
fewer instruction sets) to a build of its own; only options from an allow-list (optimisation,
debug info, targets and instruction sets, sanitizers, warnings) are taken, never one that names a
file, defines a macro or passes options to another tool.

The key is computed from world-readable inputs, so anyone can compute the library's name: a file
is loaded only because the cache vouches for it, never because of its name. Cache folders are
created 0700, and a cache is used only where its folders and files belong to the current user
and no one else can write them or a folder above them (root-owned and sticky folders such as
``/tmp`` excepted); no symbolic link inside it is followed, and a link on the way to it is
followed only where it belongs to the user or root (one that another user planted, say as
``/tmp/symreward-<uid>``, is refused). Each build records the sha256 of its library beside it
(``kernels-<key>.so.sha256``) and a cached library is loaded only if its bytes match, from the
very file that was checked; a stale, truncated or corrupt one is rebuilt. Where the cache is not
safe, the kernels are built into a private ``mkdtemp`` folder for this process instead, with one
warning, and only in a folder that others cannot rename it out of (the temp dir where it is
sticky or private, else ``/dev/shm``, ``/tmp`` or ``/var/tmp``), never in a world-writable one
that is not sticky.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import hashlib
import os
import re
import shlex
import shutil
import stat
import subprocess
import sys
import tempfile
import threading
import warnings
from collections.abc import Iterator
from pathlib import Path

__all__ = ["load", "build_error", "cache_dir", "extra_flags"]

# Each source with its compile flags. The network kernels use fast-math (reassociated sums,
# vectorised reductions); the environments must round exactly like gymnasium, so they are compiled
# strictly (no fast-math, no FMA contraction). Fast-math is for the compile step only: linking
# with it adds crtfastmath.o (GCC < 13 does so even for shared libraries), which would turn on
# flush-to-zero for the whole Python process.
_HERE = Path(__file__).parent
SOURCES = {
    _HERE / "kernels.c": ("-O3", "-march=native", "-ffast-math", "-std=c99", "-fPIC"),
    _HERE / "env.c": ("-O2", "-fno-fast-math", "-ffp-contract=off", "-std=c99", "-fPIC"),
    _HERE / "classic.c": ("-O2", "-fno-fast-math", "-ffp-contract=off", "-std=c99", "-fPIC"),
    _HERE / "rollout.c": ("-O3", "-march=native", "-std=c99", "-fPIC"),
    _HERE / "rng.c": ("-O3", "-march=native", "-std=c99", "-fPIC"),
    _HERE / "abi.c": ("-O2", "-std=c11", "-fPIC"),  # the struct layouts, for the ABI test
}
HEADERS = (_HERE / "common.h",)


def _cpu_flags() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line
    except OSError:
        pass
    import platform

    return platform.machine() + platform.processor()


def _x86_extras(cpu_flags: str) -> tuple[str, ...]:
    """kernels.c's x86 extras for a CPU with ``cpu_flags`` (a /proc/cpuinfo flags line): 512-bit
    vectors where it has AVX-512, and the AMX intrinsics only where it has AMX tiles (that code
    runs only where kernels.c's amx_enable() finds the CPU and the OS ready, and compiling it
    takes ~5x longer than the rest of kernels.c, for nothing on the CPUs most users have)."""
    flags = set(cpu_flags.split())
    # -mno-recip: exact vector sqrt and division. -ffast-math otherwise computes a vectorised
    # sqrtf(x) from the RSQRTPS / VRSQRT14PS estimate, which reads a denormal x as 0 and returns
    # inf, so the software sequence gives NaN; with fast-math at compile time only (no
    # flush-to-zero, see above) Adam's second moment of a weight whose gradient stays exactly 0
    # (a dead ReLU unit) decays into the denormals after some 10^4 steps and turns the weight
    # into NaN (seen: DQN on Acrobot-v1 with the RL Zoo's settings, every seed, at 30-42k env
    # steps; tests/test_native_denormals.py). Exact sqrt costs nothing measurable: Adam's sqrt is
    # O(parameters) per update, the matmuls O(batch x parameters).
    extras = ["-mno-recip"] if "sse2" in flags else []
    extras += ["-mprefer-vector-width=512"] if "avx512f" in flags else []
    if {"amx_tile", "amx_bf16"} <= flags:
        extras += ["-mamx-tile", "-mamx-bf16"]
    return tuple(extras)


# Tried first and dropped if the compiler rejects them (another architecture, an old compiler).
OPTIONAL_FLAGS = {_HERE / "kernels.c": _x86_extras(_cpu_flags())}
# Flags added after all of the above to every compile and to the link, for builds made to be
# checked (tests/test_native_sanitizers.py): "-fsanitize=address,undefined", or
# "-mno-avx512f -mno-amx-tile -mno-amx-bf16" for the portable loops on a CPU with AVX-512. Part
# of the cache key, so such a build never stands in for the normal one.
EXTRA_FLAGS_VAR = "SYMREWARD_NATIVE_CFLAGS"
# What the variable may carry: optimisation levels, debug info, target and instruction-set
# choices, sanitizers and a few code-generation switches, each matched whole. Nothing that
# names a file (-o, -fdump-*=PATH, -fplugin, @file), passes options to another tool (-Wl, -Wa,
# -Wp), or changes what the C means (-D, -U, -include): those could compile or run arbitrary
# code under the user's identity, as root where root trains.
_EXTRA_FLAG_PATTERNS = tuple(re.compile(p) for p in (
    r"-O[0-3sgz]?|-Ofast",
    r"-g[0-3]?|-ggdb[0-3]?",
    r"-m(arch|tune|cpu)=[A-Za-z0-9_.+-]+",
    r"-mprefer-vector-width=(128|256|512|none)",
    r"-m(no-)?[a-z0-9]+(-[a-z0-9]+)*",  # instruction sets: -mavx2, -mno-avx512f, -mno-amx-tile
    r"-f(no-)?sanitize(-recover)?=[a-z,-]+|-f(no-)?sanitize-recover",
    r"-f(no-)?(omit-frame-pointer|fast-math|tree-vectorize|unroll-loops|strict-aliasing"
    r"|trapping-math|signed-zeros|finite-math-only|stack-protector(-strong|-all)?|PIC|pic)",
    r"-W(no-)?[a-z0-9]+(-[a-z0-9]+)*(=[0-9]+)?",  # warnings (never -Wl, -Wa, -Wp: commas)
))

_lock = threading.Lock()
_lib: ctypes.CDLL | None = None
_error: str | None = None
_tried = False

_WRITABLE_BY_OTHERS = stat.S_IWGRP | stat.S_IWOTH
_DIGEST_SUFFIX = ".sha256"  # beside kernels-<key>.so: the sha256 its build recorded


class _Untrusted(RuntimeError):
    """A cache folder or file that someone other than the current user could have written."""


def cache_dir() -> Path:
    """The configured cache root: ``$SYMREWARD_CACHE`` or ``~/.cache/symreward``."""
    root = os.environ.get("SYMREWARD_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "symreward"


def _fallback_dir() -> Path:
    """Where the cache goes when :func:`cache_dir` cannot be created or written."""
    return Path(tempfile.gettempdir()) / f"symreward-{os.getuid()}"


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


#: Seconds one compiler call may take: kernels.c's size-specialised loop nests take ~15 s at -O3;
#: an instrumented build (extra flags, e.g. the sanitizers') takes minutes, more on a busy machine.
COMPILE_TIMEOUT_S, EXTRA_FLAGS_COMPILE_TIMEOUT_S = 300, 1800


def _run(cmd: list[str], cc: str, extra: tuple[str, ...] = ()) -> None:
    timeout = EXTRA_FLAGS_COMPILE_TIMEOUT_S if extra else COMPILE_TIMEOUT_S
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"{cc} failed: {proc.stderr.strip()[-2000:]}")


def extra_flags() -> tuple[str, ...]:
    """The compiler options in ``$SYMREWARD_NATIVE_CFLAGS`` (split as a shell would); raises
    RuntimeError for a word that is not an option of the kinds allowed there (an allow-list:
    see ``_EXTRA_FLAG_PATTERNS``)."""
    try:
        flags = tuple(shlex.split(os.environ.get(EXTRA_FLAGS_VAR, "")))
    except ValueError as exc:  # an unclosed quote
        raise RuntimeError(f"{EXTRA_FLAGS_VAR}: {exc}") from None
    for flag in flags:
        if not any(p.fullmatch(flag) for p in _EXTRA_FLAG_PATTERNS):
            raise RuntimeError(f"{EXTRA_FLAGS_VAR}: {flag!r} is not allowed (only optimisation "
                               "levels, -g, -march/-mtune, instruction-set switches such as "
                               "-mno-avx512f, -fsanitize=..., -fno-omit-frame-pointer and "
                               "warnings; nothing that names a file, defines a macro or passes "
                               "options to another tool)")
    return flags


def _cache_key(cc: str, extra: tuple[str, ...] = ()) -> str:
    """Hash of everything the build depends on: sources, flags (``extra``: see
    :func:`extra_flags`), compiler version, CPU flags."""
    version = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
    parts = [f"{src.name}\n{src.read_text()}\n{' '.join(flags)} "
             f"{' '.join(OPTIONAL_FLAGS.get(src, ()))}" for src, flags in SOURCES.items()]
    parts += [h.read_text() for h in HEADERS]
    parts.append(" ".join(extra))
    return hashlib.sha256("\n".join([*parts, version, _cpu_flags()]).encode()).hexdigest()[:16]


# --- trust checks -------------------------------------------------------------------------------

def _check_private(st: os.stat_result, path: Path) -> None:
    """Raise :class:`_Untrusted` unless ``path`` (``st`` its lstat) is the current user's and
    writable by no one else."""
    if st.st_uid != os.geteuid():
        raise _Untrusted(f"{path} belongs to uid {st.st_uid}, not to you (uid {os.geteuid()})")
    if st.st_mode & _WRITABLE_BY_OTHERS:
        raise _Untrusted(f"{path} is writable by others (mode {stat.S_IMODE(st.st_mode):o})")


def _check_folder(folder: Path, st: os.stat_result) -> None:
    """Whoever can write a folder above the cache can swap what is below it for their own:
    ``folder`` (``st`` its stat) must belong to root or the current user and be writable by no
    one else, unless it is sticky (like /tmp: others cannot rename or remove what is ours
    there)."""
    if st.st_uid not in (0, os.geteuid()):
        raise _Untrusted(f"{folder} belongs to uid {st.st_uid}, not to you or root")
    if st.st_mode & _WRITABLE_BY_OTHERS and not st.st_mode & stat.S_ISVTX:
        raise _Untrusted(f"{folder} is writable by others (mode {stat.S_IMODE(st.st_mode):o})")


def _resolve_trusted(path: Path) -> Path:
    """``path`` made absolute with its symbolic links resolved, where every folder on the way
    passes :func:`_check_folder` and every link belongs to the current user or root: a link
    that someone else could have planted (in a sticky /tmp anyone can create one under a name
    we use) is refused, never followed. Components that do not exist yet are kept as they are
    (the caller creates them with ``mkdir``, which follows no link). Raises
    :class:`_Untrusted`."""
    pending = list(Path(os.path.abspath(path)).parts[1:])
    here = Path("/")
    _check_folder(here, os.stat(here))
    links = 0
    while pending:
        name = pending.pop(0)
        if name in ("", "."):
            continue
        if name == "..":
            here = here.parent
            continue
        nxt = here / name
        try:
            st = os.lstat(nxt)
        except FileNotFoundError:
            return nxt.joinpath(*pending)
        if stat.S_ISLNK(st.st_mode):
            links += 1
            if links > 40:
                raise _Untrusted(f"{path}: too many levels of symbolic links")
            if st.st_uid not in (0, os.geteuid()):
                raise _Untrusted(f"{nxt} is a symbolic link of uid {st.st_uid}'s, not yours "
                                 "or root's (it could point anywhere)")
            target = Path(os.readlink(nxt))
            if target.is_absolute():
                here = Path("/")
                pending[:0] = target.parts[1:]
            else:
                pending[:0] = target.parts
            continue
        if stat.S_ISDIR(st.st_mode):
            _check_folder(nxt, st)
        here = nxt
    return here


def _private_folder(path: Path) -> None:
    """Create ``path`` 0700 unless it exists; then it must be a real folder (not a link) of the
    current user's that no one else can write."""
    with contextlib.suppress(FileExistsError):
        os.mkdir(path, 0o700)
    st = os.lstat(path)
    if not stat.S_ISDIR(st.st_mode):
        raise _Untrusted(f"{path} is not a folder (a link or a file)")
    _check_private(st, path)


def _cache_folder(root: Path) -> Path:
    """``root/native``, created and checked. Raises :class:`_Untrusted` for a folder someone else
    could write or a link someone else could have planted (:func:`_resolve_trusted`), OSError
    where it cannot be created or written (a read-only home)."""
    root = _resolve_trusted(root)  # a link the user set up is fine: its target is checked
    for folder in reversed(root.parents[:-1]):  # the missing folders above it, created 0700
        if not os.path.lexists(folder):
            with contextlib.suppress(FileExistsError):
                os.mkdir(folder, 0o700)
            st = os.lstat(folder)  # what is there now: ours, or planted in between
            if not stat.S_ISDIR(st.st_mode):
                raise _Untrusted(f"{folder} is not a folder (a link or a file)")
            _check_folder(folder, st)
    native = root / "native"
    for folder in (root, native):
        _private_folder(folder)
    if not os.access(native, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, "cannot write the kernel cache", str(native))
    return native


def _open_private(path: Path) -> int | None:
    """A read-only descriptor on the regular file ``path`` after checking it is the current
    user's and writable by no one else; None if there is no such file. Links are not followed."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise _Untrusted(f"{path} is a symbolic link") from None
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _Untrusted(f"{path} is not a regular file")
        _check_private(st, path)
    except BaseException:
        os.close(fd)
        raise
    return fd


def _sha256_fd(fd: int) -> str:
    """sha256 of the whole file behind ``fd`` (read from the start, position left at the end)."""
    os.lseek(fd, 0, os.SEEK_SET)
    with open(fd, "rb", closefd=False) as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _recorded_digest(lib: Path) -> str | None:
    """The digest the build recorded for ``lib``; None where there is none (or not one)."""
    fd = _open_private(lib.with_name(lib.name + _DIGEST_SUFFIX))
    if fd is None:
        return None
    try:
        text = os.read(fd, 256).decode("ascii", "replace").strip()
    finally:
        os.close(fd)
    return text if len(text) == 64 and all(c in "0123456789abcdef" for c in text) else None


def _open_verified(lib: Path) -> int | None:
    """A descriptor on the cached ``lib`` if it passes the checks and matches its recorded
    digest; None where it is missing, stale or damaged (a rebuild replaces it)."""
    fd = _open_private(lib)
    if fd is None:
        return None
    try:
        recorded = _recorded_digest(lib)
        if recorded is not None and recorded == _sha256_fd(fd):
            return fd
    except BaseException:
        os.close(fd)
        raise
    os.close(fd)
    return None


# --- building -----------------------------------------------------------------------------------

def _compile(cc: str, folder: Path, extra: tuple[str, ...] = ()) -> Path:
    """Compile and link the library into a new file in ``folder`` (0700), with ``extra`` flags
    last everywhere (see :func:`extra_flags`); its path."""
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=folder)
    os.close(fd)
    objs = [f"{tmp}.{src.stem}.o" for src in SOURCES]
    try:
        for (src, flags), obj in zip(SOURCES.items(), objs):
            optional = OPTIONAL_FLAGS.get(src, ())
            try:
                _run([cc, *flags, *optional, *extra, "-c", "-o", obj, str(src)], cc, extra)
            except RuntimeError:
                if not optional:
                    raise
                _run([cc, *flags, *extra, "-c", "-o", obj, str(src)], cc, extra)
        _run([cc, "-shared", *extra, "-o", tmp, *objs, "-lm"], cc, extra)
        os.chmod(tmp, 0o700)  # the linker applies the umask; the cache checks want it private
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    finally:
        for obj in objs:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(obj)
    return Path(tmp)


def _write_atomically(path: Path, text: str) -> None:
    """Replace ``path`` by a 0600 file holding ``text``, whole or not at all."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with open(fd, "w", encoding="ascii") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _install(built: Path, lib: Path) -> None:
    """Move a fresh build into the cache as ``lib``, recording its digest beside it. A kill in
    between leaves a library without a matching digest, which the next load rebuilds."""
    with open(built, "rb") as f:
        digest = hashlib.file_digest(f, "sha256").hexdigest()
    os.replace(built, lib)  # atomic: a reader sees the old file or the new one, never half
    _write_atomically(lib.with_name(lib.name + _DIGEST_SUFFIX), digest + "\n")


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``folder``'s lock file: one process builds, the others wait and
    then find its library (without locks, as on some network file systems, each builds)."""
    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    try:
        with contextlib.suppress(OSError):
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _announce_build() -> None:
    """One line on an interactive stderr; silent where stderr is a file or a pipe (tests, JSON)."""
    if sys.stderr is not None and sys.stderr.isatty():
        print("symreward: building CPU kernels (once)...", file=sys.stderr, flush=True)


def _dlopen(fd: int, path: Path) -> ctypes.CDLL:
    """Load the library open on ``fd``: through /proc the loader maps the very file that was
    checked, not whatever ``path`` names by then."""
    via_proc = f"/proc/self/fd/{fd}"
    return ctypes.CDLL(via_proc if os.path.exists(via_proc) else str(path))


def _load_cached(cc: str, folder: Path, key: str, extra: tuple[str, ...]) -> ctypes.CDLL:
    """The library from the checked cache ``folder``, built and installed there if missing or
    damaged. Raises :class:`_Untrusted` if what is there could be someone else's."""
    lib = folder / f"kernels-{key}.so"
    with _locked(folder):
        fd = _open_verified(lib)
        if fd is None:
            _announce_build()
            _install(_compile(cc, folder, extra), lib)
            fd = _open_verified(lib)
            if fd is None:
                raise RuntimeError(f"the library just built at {lib} does not match its digest")
    try:
        return _dlopen(fd, lib)
    finally:
        os.close(fd)


#: Where a private build may go, in this order; the first that :func:`_private_build_parent`
#: accepts is used.
PRIVATE_BUILD_PARENTS = ("/dev/shm", "/tmp", "/var/tmp")


def _private_build_parent() -> Path:
    """A folder to make a private build folder in: the first of the temp dir and
    :data:`PRIVATE_BUILD_PARENTS` that is a folder whose every folder on the way (itself
    included) passes :func:`_check_folder`. In a folder that others can write and that is not
    sticky, anyone can rename our build folder away and put one of theirs, holding their object
    files, under its name while the compiler runs; in a sticky one they cannot. Raises
    RuntimeError where none qualifies."""
    reasons = []
    for candidate in dict.fromkeys((tempfile.gettempdir(), *PRIVATE_BUILD_PARENTS)):
        try:
            folder = _resolve_trusted(Path(candidate))
            st = os.lstat(folder)
            if not stat.S_ISDIR(st.st_mode):
                raise _Untrusted(f"{folder} is not a folder")
            _check_folder(folder, st)
            return folder
        except (_Untrusted, OSError) as exc:
            reasons.append(str(exc))
    raise RuntimeError("no safe folder for a private kernel build: " + "; ".join(reasons))


def _load_private(cc: str, extra: tuple[str, ...]) -> ctypes.CDLL:
    """Build the library into a fresh private folder (0700, made with ``mkdir``, in a parent
    that no one else can rename it out of: :func:`_private_build_parent`), load it and remove
    the folder."""
    folder = Path(tempfile.mkdtemp(prefix="symreward-native-", dir=_private_build_parent()))
    try:
        _check_private(os.lstat(folder), folder)
        built = _compile(cc, folder, extra)
        fd = _open_private(built)
        if fd is None:
            raise RuntimeError(f"the library just built at {built} is gone")
        try:
            return _dlopen(fd, built)
        finally:
            os.close(fd)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _usable_cache_folder() -> Path:
    """The checked native folder of the configured cache, or of the temp-dir fallback where the
    configured one cannot be created or written."""
    try:
        return _cache_folder(cache_dir())
    except _Untrusted:
        raise
    except OSError:  # read-only home, a file in the way: a per-user folder in the temp dir
        return _cache_folder(_fallback_dir())


def _build_and_load(cc: str) -> ctypes.CDLL:
    """The kernel library from the cache, or from a private build where the cache is unsafe."""
    extra = extra_flags()
    key = _cache_key(cc, extra)
    try:
        return _load_cached(cc, _usable_cache_folder(), key, extra)
    except _Untrusted as why:
        warnings.warn(f"symreward: not using the kernel cache: {why}; building a private copy "
                      "for this process (make that path yours and not writable by others, or "
                      "set SYMREWARD_CACHE to a folder only you can write)", RuntimeWarning,
                      stacklevel=3)
        return _load_private(cc, extra)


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
                _lib = _build_and_load(cc)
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
