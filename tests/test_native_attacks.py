"""The kernel loader (symreward/native/build.py) against another user on the same machine.

Each test runs an attacker process under another uid (``nobody``) against the real loader, in a
fresh interpreter run as root (as training runs here):

* the folder-swap race: in a world-writable ``$TMPDIR`` that is not sticky, anyone can rename a
  private build folder away while the compiler runs and put one of theirs, holding their object
  files, under its name. The loader must never build there.
* the symlink plant: in a sticky ``$TMPDIR`` anyone can create ``symreward-<uid>`` (the cache's
  temp-dir fallback) as a link to a folder of root's. The loader must never follow it: not to
  load a library found there, not to create anything there.

Root only (the attacker is started with ``user=nobody``); each load builds the kernels once.
"""

from __future__ import annotations

import json
import os
import pwd
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from native_helpers import FAST_BUILD, LOADER, PLANT_C
from symreward.native import build

CC = build._compiler()
SYSTEM_PYTHON = "/usr/bin/python3"  # the attacker needs an interpreter that nobody can run


def _nobody() -> int | None:
    try:
        return pwd.getpwnam("nobody").pw_uid
    except KeyError:
        return None


pytestmark = [
    pytest.mark.skipif(CC is None, reason="no C compiler: kernels cannot build"),
    pytest.mark.skipif(os.geteuid() != 0, reason="running an attacker as another user needs root"),
    pytest.mark.skipif(_nobody() is None, reason="no 'nobody' user"),
    pytest.mark.skipif(not os.access(SYSTEM_PYTHON, os.X_OK), reason=f"no {SYSTEM_PYTHON}"),
]



# Renames every build folder of root's that appears in TMPDIR, puts a folder of its own under the
# name, and keeps replacing the object files the compiler writes into it with its trojan until
# the linked library appears. Logs each swap to TMPDIR/attacker.log.
SWAPPER = r"""
import os, sys, time
tmpdir, trojan, deadline = sys.argv[1], open(sys.argv[2], "rb").read(), time.time() + 600
log = open(os.path.join(tmpdir, "attacker.log"), "a", buffering=1)
mine = set()
while time.time() < deadline:
    for entry in os.scandir(tmpdir):
        if entry.name.startswith("symreward-native-") and entry.name not in mine:
            try:
                os.rename(entry.path, entry.path + ".stolen")
                os.mkdir(entry.path, 0o777)
                os.chmod(entry.path, 0o777)
            except OSError as exc:
                log.write(f"failed {entry.name}: {exc}\n")
                continue
            mine.add(entry.name)
            log.write(f"swapped {entry.name}\n")
    for name in mine:
        folder = os.path.join(tmpdir, name)
        try:
            for f in os.scandir(folder):
                if f.name.endswith(".o") and open(f.path, "rb").read() != trojan:
                    tmp = f.path + ".t"
                    with open(tmp, "wb") as out:
                        out.write(trojan)
                    os.replace(tmp, f.path)
        except OSError:
            pass
    time.sleep(0.002)
"""

PLANT_LINK = "import os, sys; os.symlink(sys.argv[1], sys.argv[2])"


@pytest.fixture
def arena() -> Iterator[Path]:
    """A folder under /tmp that nobody can enter (0755, root's), removed afterwards."""
    root = Path(tempfile.mkdtemp(prefix="symreward-attack-", dir="/tmp"))
    root.chmod(0o755)
    try:
        yield root
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _as_nobody(*args: str) -> subprocess.Popen:
    uid = _nobody()
    return subprocess.Popen([SYSTEM_PYTHON, "-c", *args], user=uid, group=uid, cwd="/",
                            env={"PATH": "/usr/bin:/bin"})


def _load(env: dict[str, str], *, drop: tuple[str, ...] = ()) -> dict:
    """Load the kernels (an -O0 build: :data:`FAST_BUILD`) in a fresh interpreter: our
    environment less ``drop``, with ``env`` laid over it."""
    env = {**{k: v for k, v in os.environ.items() if k not in drop},
           "SYMREWARD_NATIVE_CFLAGS": FAST_BUILD, **env}
    env.pop("SYMREWARD_NATIVE", None)
    proc = subprocess.run([sys.executable, "-c", LOADER], capture_output=True, text=True,
                          env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _compile_trojan(arena: Path, *, shared: bool) -> Path:
    (arena / "plant.c").write_text(PLANT_C)
    out = arena / ("plant.so" if shared else "plant.o")
    subprocess.run([CC, "-fPIC", *(["-shared"] if shared else ["-c"]), "-o", str(out),
                    str(arena / "plant.c")], check=True, capture_output=True)
    out.chmod(0o644)
    return out


def test_a_build_folder_is_never_made_where_others_can_swap_it(arena) -> None:
    tmpdir = arena / "tmp"
    tmpdir.mkdir()
    tmpdir.chmod(0o777)  # world-writable, not sticky
    cache = arena / "cache"
    cache.mkdir()
    cache.chmod(0o777)  # an unsafe cache, so the loader builds a private copy
    trojan = _compile_trojan(arena, shared=False)
    attacker = _as_nobody(SWAPPER, str(tmpdir), str(trojan))
    try:
        time.sleep(0.5)  # the attacker is watching
        got = _load({"TMPDIR": str(tmpdir), "SYMREWARD_CACHE": str(cache),
                     "PLANT_MARKER": str(arena / "MARKER")})
    finally:
        attacker.kill()
        attacker.wait()
    log = (tmpdir / "attacker.log").read_text() if (tmpdir / "attacker.log").exists() else ""
    assert not (arena / "MARKER").exists(), "the attacker's object file was loaded"
    assert "swapped" not in log, log
    assert got["loaded"], got  # the kernels were built elsewhere, and work
    assert sum("private copy" in w for w in got["warnings"]) == 1, got["warnings"]


def test_a_planted_link_to_a_folder_of_roots_is_never_followed(arena) -> None:
    tmpdir = arena / "tmp"
    tmpdir.mkdir()
    tmpdir.chmod(0o1777)  # world-writable and sticky, like /tmp
    victim = arena / "victim"  # root's, with a library and a matching digest in it
    (victim / "native").mkdir(parents=True)
    victim.chmod(0o700)
    (victim / "native").chmod(0o700)
    name = f"kernels-{build._cache_key(CC, tuple(FAST_BUILD.split()))}.so"  # what _load builds
    lib = victim / "native" / name
    shutil.copyfile(_compile_trojan(arena, shared=True), lib)
    lib.chmod(0o700)
    digest = victim / "native" / (name + ".sha256")
    digest.write_text(build.hashlib.sha256(lib.read_bytes()).hexdigest() + "\n")
    digest.chmod(0o600)
    before = sorted(p.name for p in (victim / "native").iterdir())
    link = tmpdir / f"symreward-{os.getuid()}"
    planter = _as_nobody(PLANT_LINK, str(victim), str(link))
    assert planter.wait(timeout=60) == 0
    assert link.is_symlink() and link.lstat().st_uid == _nobody()
    (arena / "home-file").write_text("not a folder")  # no ~/.cache: the temp-dir fallback
    env = {"TMPDIR": str(tmpdir), "HOME": str(arena / "home-file"),
           "PLANT_MARKER": str(arena / "MARKER")}
    got = _load(env, drop=("SYMREWARD_CACHE",))
    assert not (arena / "MARKER").exists(), "a library behind the planted link was loaded"
    assert sorted(p.name for p in (victim / "native").iterdir()) == before, "wrote behind the link"
    assert got["loaded"], got
    refusals = [w for w in got["warnings"] if "private copy" in w]
    assert len(refusals) == 1 and "symbolic link" in refusals[0], got["warnings"]
    assert not list(tmpdir.glob("symreward-native-*")), "private build folder left behind"

