"""Shared pieces of the kernel-loader tests (no tests here): a library whose constructor
writes a marker file, the script that loads the kernels in a fresh interpreter, and the fast
build those loads use."""

from __future__ import annotations

import os

#: A shared library's source whose constructor writes the file named by $PLANT_MARKER: loaded,
#: it leaves that file behind.
PLANT_C = r"""
#include <stdio.h>
#include <stdlib.h>
__attribute__((constructor)) static void planted(void) {
    const char *path = getenv("PLANT_MARKER");
    FILE *f = path ? fopen(path, "w") : NULL;
    if (f) { fputs("constructor ran\n", f); fclose(f); }
}
"""

#: Loads the kernels and prints, as JSON, whether it did, why not, and symreward's warnings.
LOADER = """
import json, warnings
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:
    from symreward.native import build_error, kernels
    k = kernels()
print(json.dumps({"loaded": k is not None, "why": build_error(),
                  "warnings": [str(w.message) for w in caught
                               if str(w.message).startswith("symreward:")]}))
"""

#: These tests are about which library the loader trusts, not about the kernels' speed: an -O0
#: build (a second, against ~10 s at -O3; a cache key of its own) keeps each load short.
FAST_BUILD = (os.environ.get("SYMREWARD_NATIVE_CFLAGS", "") + " -O0").strip()
