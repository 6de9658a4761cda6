"""The native-kernel cache (symreward/native/build.py) loads only libraries it built itself.

A library planted under the computed ``kernels-<key>.so`` name (the key is a hash of
world-readable inputs, so anyone can compute it) in any cache location (``$SYMREWARD_CACHE``,
``~/.cache/symreward``, the ``$TMPDIR/symreward-<uid>`` fallback) must never be loaded: not when
the file or a folder belongs to someone else, not when a folder is writable by others, not through
a symbolic link, and not when it sits in the user's own private folder with the wrong content.
In every case training still gets working kernels (a fresh build). A truncated cached library
(which used to kill every training command with SIGBUS) is rebuilt.

Each load runs in a subprocess: the library is loaded once per process, and a planted or broken
library must not be able to take pytest down with it. Ownership cases need root (``os.chown`` to
the ``nobody`` user); each load builds the kernels (a few seconds), so the rarer variants are in
the slow suite.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from native_helpers import FAST_BUILD, LOADER, PLANT_C
from symreward.native.build import _compiler

CC = _compiler()
NOBODY = 65534
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler: kernels cannot build")
needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="chown to another user needs root")




@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The native folder of a cache built from scratch by the code under test (one build shared
    by the tests): its library has the name anyone can compute."""
    root = tmp_path_factory.mktemp("reference") / "cache"
    got = _load(_env(tmp_path_factory.mktemp("ref-tmp"), SYMREWARD_CACHE=root))
    _assert_loaded(got)
    assert not got["warnings"], got
    return root / "native"


@pytest.fixture(scope="module")
def planted_lib(tmp_path_factory) -> Path:
    """A shared library whose constructor writes the file named by $PLANT_MARKER."""
    folder = tmp_path_factory.mktemp("plant")
    (folder / "plant.c").write_text(PLANT_C)
    subprocess.run([CC, "-shared", "-fPIC", "-o", str(folder / "plant.so"),
                    str(folder / "plant.c")], check=True, capture_output=True)
    return folder / "plant.so"


def _lib_name(reference: Path) -> str:
    (lib,) = reference.glob("kernels-*.so")
    return lib.name


def _env(tmp: Path, **overrides: os.PathLike | str | None) -> dict[str, str]:
    """The environment of a load: TMPDIR inside the test, an -O0 build (:data:`FAST_BUILD`),
    plus the given overrides (None removes a variable)."""
    env = {**os.environ, "TMPDIR": str(tmp), "PLANT_MARKER": str(tmp / "MARKER"),
           "SYMREWARD_NATIVE_CFLAGS": FAST_BUILD}
    for name, value in overrides.items():
        if value is None:
            env.pop(name, None)
        else:
            env[name] = str(value)
    return env


def _load(env: dict[str, str]) -> dict:
    """Load the kernels in a fresh interpreter: what it reports, with its exit status ("rc",
    negative for a signal) and the end of its stderr."""
    env.pop("SYMREWARD_NATIVE", None)
    proc = subprocess.run([sys.executable, "-c", LOADER], capture_output=True, text=True,
                          env=env, timeout=300)
    got = {"rc": proc.returncode, "stderr": proc.stderr[-3000:]}
    if proc.returncode == 0:
        got |= json.loads(proc.stdout.strip().splitlines()[-1])
    return got


def _assert_loaded(got: dict) -> None:
    assert got["rc"] == 0 and got["loaded"], got


def _plant(planted_lib: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(planted_lib, target)
    target.chmod(0o700)


def _assert_not_loaded(tmp: Path, got: dict, *, warned: bool) -> None:
    """The planted constructor never ran, working kernels were loaded anyway, with exactly one
    warning where the cache was refused, and no private build folder was left behind."""
    assert not (tmp / "MARKER").exists(), "the planted library was loaded"
    _assert_loaded(got)
    refusals = [w for w in got["warnings"] if "private copy" in w]
    assert len(refusals) == (1 if warned else 0), got["warnings"]
    assert not list(tmp.glob("symreward-native-*")), "private build folder left behind"


def _nobody_owns(path: Path) -> None:
    os.chown(path, NOBODY, NOBODY, follow_symlinks=False)


# how to plant into a cache folder (the folder holding kernels-<key>.so); True: the cache must be
# refused with a warning, False: it is the user's own folder and the library is simply rebuilt
def _file_owned_by_nobody(native: Path, lib: Path, planted: Path, reference: Path) -> bool:
    _plant(planted, lib)
    _nobody_owns(lib)
    return True


def _folder_writable_by_all(native: Path, lib: Path, planted: Path, reference: Path) -> bool:
    _plant(planted, lib)
    native.chmod(0o777)
    return True


def _root_owned_by_nobody(native: Path, lib: Path, planted: Path, reference: Path) -> bool:
    _plant(planted, lib)
    for folder in (native.parent, native):
        _nobody_owns(folder)
    return True


def _symlink(native: Path, lib: Path, planted: Path, reference: Path) -> bool:
    native.mkdir(parents=True, exist_ok=True)
    lib.symlink_to(planted)
    return True


def _wrong_content(native: Path, lib: Path, planted: Path, reference: Path) -> bool:
    """Right owner and modes, whatever else the build keeps beside its library, wrong bytes."""
    shutil.copytree(reference, native, dirs_exist_ok=True)
    shutil.copyfile(planted, lib)
    return False


def _cache_location(where: str, tmp: Path) -> tuple[Path, dict[str, str]]:
    """(the native folder the loader will look in, its environment) for one cache location."""
    if where == "SYMREWARD_CACHE":
        return tmp / "cache" / "native", _env(tmp, SYMREWARD_CACHE=tmp / "cache")
    if where == "home":
        home = tmp / "home"
        home.mkdir()
        return home / ".cache" / "symreward" / "native", _env(tmp, HOME=home, SYMREWARD_CACHE=None)
    # the temp-dir fallback: the home cache cannot be created (a file where home should be)
    (tmp / "home-file").write_text("not a folder")
    return (tmp / f"symreward-{os.getuid()}" / "native",
            _env(tmp, HOME=tmp / "home-file", SYMREWARD_CACHE=None))


CASES = [
    pytest.param("SYMREWARD_CACHE", _file_owned_by_nobody, marks=needs_root),
    pytest.param("SYMREWARD_CACHE", _wrong_content),
    pytest.param("SYMREWARD_CACHE", _symlink),
    pytest.param("home", _folder_writable_by_all),
    pytest.param("temp-dir fallback", _root_owned_by_nobody, marks=needs_root),
    pytest.param("SYMREWARD_CACHE", _root_owned_by_nobody, marks=[needs_root, pytest.mark.slow]),
    pytest.param("SYMREWARD_CACHE", _folder_writable_by_all, marks=pytest.mark.slow),
    pytest.param("home", _file_owned_by_nobody, marks=[needs_root, pytest.mark.slow]),
    pytest.param("home", _wrong_content, marks=pytest.mark.slow),
    pytest.param("temp-dir fallback", _wrong_content, marks=pytest.mark.slow),
    pytest.param("temp-dir fallback", _symlink, marks=pytest.mark.slow),
]


@pytest.mark.parametrize(("where", "plant"), CASES)
def test_a_planted_library_is_never_loaded(where, plant, tmp_path, reference, planted_lib) -> None:
    native, env = _cache_location(where, tmp_path)
    lib = native / _lib_name(reference)
    refused = plant(native, lib, planted_lib, reference)
    got = _load(env)
    _assert_not_loaded(tmp_path, got, warned=refused)
    if not refused:  # the user's own folder: the bad file was replaced by a real build
        assert lib.read_bytes() != planted_lib.read_bytes()


def test_a_truncated_cached_library_is_rebuilt(tmp_path, reference) -> None:
    cache = tmp_path / "cache"
    shutil.copytree(reference.parent, cache)
    lib = cache / "native" / _lib_name(reference)
    full = lib.stat().st_size
    os.truncate(lib, full // 2)
    got = _load(_env(tmp_path, SYMREWARD_CACHE=cache))
    _assert_loaded(got)  # it used to die of SIGBUS (rc -7) on every load
    assert not got["warnings"], got
    assert lib.stat().st_size > full // 2


def test_cache_folders_and_files_are_private_to_the_user(reference) -> None:
    for path in (reference.parent, reference, *reference.iterdir()):
        st = path.lstat()
        assert st.st_uid == os.getuid(), path
        assert stat.S_IMODE(st.st_mode) & 0o077 == 0, (path, oct(st.st_mode))
