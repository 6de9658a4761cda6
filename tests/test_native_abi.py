"""The C interface of the kernels (symreward/native/common.h) and its one ctypes mirror
(symreward/native/abi.py) agree: every struct's field names, offsets, sizes and types, the
named sizes and row layouts, and every exported function's parameter and return types. A
mismatch here is a silent memory corruption at run time (ctypes passes whatever it is told).
"""

from __future__ import annotations

import ctypes
import re
import subprocess
from pathlib import Path

import pytest

from symreward.native import abi, build, kernels

pytestmark = pytest.mark.skipif(build._compiler() is None,
                                reason="no C compiler: kernels cannot build")
NATIVE = Path(build.__file__).parent
HEADER = (NATIVE / "common.h").read_text()


@pytest.fixture(scope="module")
def lib() -> ctypes.CDLL:
    k = kernels()
    assert k is not None, "the kernel library did not build although a compiler is present"
    return k.lib


def _kind(ctype: type) -> str:
    """The kind abi.c's table gives a field of this ctypes type."""
    if issubclass(ctype, (ctypes.c_void_p, ctypes.c_char_p, ctypes._Pointer)):
        return "ptr"
    sized = {ctypes.c_int32: "i32", ctypes.c_int64: "i64", ctypes.c_float: "f32",
             ctypes.c_double: "f64"}
    return sized.get(ctype, f"unmapped {ctype.__name__}")


def _without_comments(text: str) -> str:
    return re.sub(r"/\*.*?\*/", " ", text, flags=re.S)


def _header_structs() -> dict[str, list[str]]:
    """Field names, in order, of each ``typedef struct { ... } name;`` in common.h."""
    structs = {}
    for body, name in re.findall(r"typedef struct \{(.*?)\}\s*(\w+);", _without_comments(HEADER),
                                 flags=re.S):
        fields = []
        for decl in filter(str.strip, body.split(";")):
            for part in decl.split(","):
                fields.append(re.search(r"(\w+)\s*(\[[^\]]*\])?\s*$", part).group(1))
        structs[name] = fields
    return structs


def _header_prototypes() -> dict[str, tuple[str, list[str]]]:
    """name -> (return type, parameter types) of every function declared in common.h."""
    text = _without_comments(HEADER)
    text = re.sub(r"^\s*#.*?(?<!\\)$", " ", text, flags=re.M | re.S)  # preprocessor lines
    text = re.sub(r"typedef struct \{.*?\}\s*\w+;", " ", text, flags=re.S)
    text = re.sub(r"enum\s*\w*\s*\{.*?\};", " ", text, flags=re.S)
    protos = {}
    for ret, name, params in re.findall(r"([A-Za-z_][\w\s]*?\**)\s*\b(\w+)\s*\(([^;()]*)\)\s*;",
                                        text):
        params = " ".join(params.split())
        types = [] if params in ("", "void") else [p.rsplit(None, 1)[0] if "*" not in p
                                                   else "ptr" for p in params.split(",")]
        protos[name] = (" ".join(ret.split()), [t.strip() for t in types])
    return protos


_C_SCALARS = {"int": ctypes.c_int, "int64_t": ctypes.c_int64, "float": ctypes.c_float,
              "double": ctypes.c_double}


def test_every_struct_mirror_matches_the_compiled_layout(lib: ctypes.CDLL) -> None:
    table: dict[str, list[tuple[str, str, int, int]]] = {}
    sizes = {}
    for record, field, kind, offset, size in abi.c_fields(lib):
        if field:
            table.setdefault(record, []).append((field, kind, offset, size))
        else:
            sizes[record] = size
    mirrors = {cls.c_name: cls for cls in abi.STRUCTS}
    assert set(mirrors) == set(sizes) == set(_header_structs())
    for name, cls in mirrors.items():
        fields = [(f, _kind(t), getattr(cls, f).offset, getattr(cls, f).size)
                  for f, t in cls._fields_]
        assert fields == table[name], name
        assert ctypes.sizeof(cls) == sizes[name], name
        assert all(kind != "unknown" for _, kind, _, _ in table[name]), name


def test_the_layout_table_lists_every_field_the_header_declares(lib: ctypes.CDLL) -> None:
    # a field left out of abi.c's table (and of the mirror) could hide in padding
    listed: dict[str, list[str]] = {}
    for record, field, *_ in abi.c_fields(lib):
        if field:
            listed.setdefault(record, []).append(field)
    assert listed == _header_structs()


def test_named_sizes_and_row_layouts_match_the_compiled_ones(lib: ctypes.CDLL) -> None:
    assert abi.c_constants(lib) == {name: getattr(abi, name) for name in abi.CONSTANT_NAMES}
    assert abi.STANDARD_SIZES == (abi.STD_I, abi.STD_H1, abi.STD_H2, abi.STD_O)
    # the trainers' row layouts (symreward.rl.ppo, symreward.rl.dqn) are these
    assert abi.PPO_ROW == abi.OBS_DIM + 5 and abi.DQN_ROW == 2 * abi.OBS_DIM + 3


def test_every_exported_function_is_declared_and_bound_with_its_c_types(lib: ctypes.CDLL) -> None:
    protos = _header_prototypes()
    assert set(protos) == set(abi.SIGNATURES)
    for name, (ret, params) in protos.items():
        argtypes, restype = abi.SIGNATURES[name]
        expected = [ctypes.c_void_p if p == "ptr" else _C_SCALARS[p] for p in params]
        assert list(argtypes) == expected, name
        if ret == "void":
            assert restype is None, name
        elif ret.endswith("*"):
            assert issubclass(restype, (ctypes.c_void_p, ctypes._Pointer)), name
        else:
            assert restype is _C_SCALARS[ret], name
        fn = getattr(lib, name)
        assert fn.argtypes == list(argtypes) and fn.restype is restype, name


def _syntax_check(cc: str, src: Path, flags: tuple[str, ...]) -> subprocess.CompletedProcess:
    return subprocess.run([cc, *flags, "-fsyntax-only", "-Wvla", "-Wmissing-prototypes",
                           "-Werror=vla", "-Werror=missing-prototypes", str(src)],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("isa", ["native", "portable"])
def test_sources_declare_every_export_in_the_header_and_use_no_stack_arrays(isa: str) -> None:
    # -Wmissing-prototypes: an exported definition without a declaration in common.h (so the
    # compiler would not check it against what abi.py binds); -Wvla: a stack array whose size
    # comes at run time (a large minibatch or network would overflow the stack)
    cc = build._compiler()
    portable = ("-mno-avx512f", "-mno-amx-tile", "-mno-amx-bf16")
    for src, flags in build.SOURCES.items():
        optional = build.OPTIONAL_FLAGS.get(src, ())
        extra = portable if isa == "portable" else ()
        proc = _syntax_check(cc, src, (*flags, *optional, *extra))
        if proc.returncode and optional and "-Werror" not in proc.stderr:
            proc = _syntax_check(cc, src, (*flags, *extra))  # a compiler without the x86 extras
        assert proc.returncode == 0, f"{src.name}: {proc.stderr[-3000:]}"


def test_the_build_has_what_its_flags_ask_for(lib: ctypes.CDLL) -> None:
    # the instruction sets of kernels.c and ASan as the compiler defines them for its flags
    # (with $SYMREWARD_NATIVE_CFLAGS, as tests/test_native_sanitizers.py builds it)
    src = NATIVE / "kernels.c"
    base, extra = build.SOURCES[src], build.extra_flags()
    for optional in (build.OPTIONAL_FLAGS.get(src, ()), ()):  # as build._compile falls back
        proc = subprocess.run([build._compiler(), *base, *optional, *extra, "-dM", "-E", "-x", "c",
                               "/dev/null"], capture_output=True, text=True, timeout=60)
        if proc.returncode == 0:
            break
    macros = proc.stdout.split()
    features = lib.kernels_build_features()
    assert bool(features & abi.BUILD_AVX512F) == ("__AVX512F__" in macros)
    assert bool(features & abi.BUILD_AMX) == ("__AMX_TILE__" in macros and "__AMX_BF16__" in macros)
    assert bool(features & abi.BUILD_ASAN) == ("__SANITIZE_ADDRESS__" in macros)


def test_extra_build_flags_are_checked_and_get_a_library_of_their_own(monkeypatch) -> None:
    cc = build._compiler()
    monkeypatch.setenv(build.EXTRA_FLAGS_VAR, "-fsanitize=address,undefined  -mno-avx512f")
    assert build.extra_flags() == ("-fsanitize=address,undefined", "-mno-avx512f")
    assert build._cache_key(cc, build.extra_flags()) != build._cache_key(cc, ())
    for bad in ("-o /tmp/elsewhere.so", "-fPIC /tmp/evil.c", "-L/tmp -lhack",
                "-Wl,/tmp/evil.o", "-fplugin=/tmp/evil.so", "-DX='unclosed",
                # a macro can turn a kernel into a constructor that runs system() at load
                "-Dhidden1_fwd=__attribute__((constructor))evil", "-UNDEBUG",
                "-fdump-final-insns=/tmp/written", "-include /etc/passwd", "@/tmp/opts",
                "-B/tmp/tools", "-specs=/tmp/evil.specs", "-save-temps", "-I/tmp",
                "-fprofile-generate=/tmp/p", "-Wa,-o/tmp/x", "-Wp,-DX", "-march=native;id"):
        monkeypatch.setenv(build.EXTRA_FLAGS_VAR, bad)
        with pytest.raises(RuntimeError, match=build.EXTRA_FLAGS_VAR):
            build.extra_flags()
    # what users need stays allowed: levels, debug info, targets, ISA switches, sanitizers
    good = ("-O2 -g -march=x86-64-v3 -mtune=znver3 -mno-avx512f -mno-amx-tile -mno-amx-bf16 "
            "-mavx2 -mfma -fsanitize=address,undefined -fno-sanitize-recover=all "
            "-fno-omit-frame-pointer -Wall -Werror -mprefer-vector-width=256")
    monkeypatch.setenv(build.EXTRA_FLAGS_VAR, good)
    assert build.extra_flags() == tuple(good.split())


@pytest.mark.parametrize(("cpu_flags", "extras"), [
    # -mno-recip on every x86 CPU: exact vector sqrt (tests/test_native_denormals.py)
    ("flags : fpu sse2 avx2 fma", ("-mno-recip",)),  # AMD Zen 3: no AVX-512, no AMX
    ("flags : sse2 avx2 avx512f avx512bw", ("-mno-recip", "-mprefer-vector-width=512")),
    ("flags : sse2 avx512f amx_tile amx_bf16 amx_int8",
     ("-mno-recip", "-mprefer-vector-width=512", "-mamx-tile", "-mamx-bf16")),
    ("flags : sse2 avx512f amx_tile", ("-mno-recip", "-mprefer-vector-width=512")),  # no bf16
    ("Features : fp asimd", ()),  # aarch64
])
def test_x86_extras_follow_the_cpu(cpu_flags, extras) -> None:
    # the AMX code is compiled only where it can run: it takes most of kernels.c's build time
    assert build._x86_extras(cpu_flags) == extras
