"""The C/OpenMP peer: bench/peers/shade.c compiled now with the system compiler.

Three builds, each recorded with its flags and the compiler's own
vectorisation report (gcc -fopt-info-vec, clang -Rpass=loop-vectorize):

- "c": -O3 -march=native -fopenmp, IEEE float and libm's powf/sqrtf: the
  pixel loop does not vectorise (scalar calls, errno);
- "c_kernelpow": the same plus -DKERNEL_POW, the kernel's own pow
  polynomial, and -fno-math-errno -fno-trapping-math (neither changes a
  result: no errno, no floating-point exception flags, which OpenCL kernels
  do not have either): the float kernel's maths, no fast-math, and a pixel
  loop gcc vectorises;
- "c_fastmath": "c" plus -ffast-math (powf through libmvec): the
  counterpart of precision='fast'.

The suites headline the fastest of them (BEST: the smallest median time).
compiler() returns None when no C compiler is found; the suites then skip
this peer with a note."""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).with_name("shade.c")
BASE_FLAGS = ["-O3", "-march=native", "-fopenmp", "-shared", "-fPIC"]
BUILDS = {"c": [], "c_kernelpow": ["-fno-math-errno", "-fno-trapping-math", "-DKERNEL_POW"], "c_fastmath": ["-ffast-math"]}
LABELS = {"c": "C/OpenMP -O3", "c_kernelpow": "C/OpenMP -O3, kernel's pow, no fast-math",
          "c_fastmath": "C/OpenMP -O3 -ffast-math"}


def vectorizer_flags(cc: str) -> list:
    """The flags that make this compiler report what it vectorised and why
    not (written to stderr)."""
    version = compiler_version(cc).lower()
    if "clang" in version:
        return ["-Rpass=loop-vectorize", "-Rpass-missed=loop-vectorize"]
    return ["-fopt-info-vec-optimized", "-fopt-info-vec-missed"]


def vector_report(text: str, limit: int = 80) -> list:
    """The report's lines about shade.c's loops, duplicates dropped, in order
    (the missed-loop notes repeat once per inlined call site)."""
    seen, out = set(), []
    for line in text.splitlines():
        if SOURCE.name not in line or not ("vectoriz" in line or "vectoris" in line):
            continue
        line = line.split(SOURCE.name, 1)[1].lstrip(":")
        if line not in seen:
            seen.add(line)
            out.append(line)
    return out[:limit]


def compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def compiler_version(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=20).stdout
        return out.splitlines()[0].strip() if out else "?"
    except (OSError, subprocess.SubprocessError):
        return "?"


def hot_loop_vectorized(report: list) -> bool:
    """Whether the compiler's report says the pixel loop of the common case
    (marked HOT LOOP in shade.c) was vectorised.  gcc names a loop by the
    line of its for or of its body's statement (the two lines after)."""
    for number, line in enumerate(SOURCE.read_text().splitlines(), 1):
        if "HOT LOOP" in line:
            lines = {f"{number + k}:" for k in range(3)}
            return any(r.split(":", 1)[0] + ":" in lines and "optimized" in r for r in report)
    return False


class CShade:
    """One compiled build; call it like the kernel."""

    def __init__(self, build: str = "c"):
        cc = compiler()
        if cc is None:
            raise RuntimeError("no C compiler found (set CC, or install gcc/clang)")
        flags = BASE_FLAGS + BUILDS[build]
        source = SOURCE.read_bytes()
        digest = hashlib.sha1(source + " ".join([cc] + flags).encode()).hexdigest()[:12]
        folder = Path(tempfile.gettempdir()) / f"clshade-bench-{os.getuid() if hasattr(os, 'getuid') else 0}"
        folder.mkdir(exist_ok=True)
        lib = folder / f"shade-{build}-{digest}.so"
        report = lib.with_suffix(".vec.txt")
        if not lib.exists() or not report.exists():
            tmp = lib.with_suffix(f".{os.getpid()}.tmp")
            proc = subprocess.run([cc, *flags, *vectorizer_flags(cc), str(SOURCE), "-o", str(tmp), "-lm"],
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"compiling {SOURCE.name} failed: {proc.stderr.strip()[:2000]}")
            report.write_text(proc.stderr)
            os.replace(tmp, lib)
        self.flags = " ".join(flags)
        self.label = LABELS[build]
        self.vector_report = vector_report(report.read_text())
        self.vectorized_loops = sum(1 for line in self.vector_report if "optimized" in line)
        self.hot_loop_vectorized = hot_loop_vectorized(self.vector_report)
        self.compiler = compiler_version(cc)
        self.lib = ctypes.CDLL(str(lib))
        f = ctypes.c_float
        p = ctypes.c_void_p
        self.lib.shade_pixels.argtypes = [ctypes.c_int, p, p, p, f, f, f, f, ctypes.c_int, p, p, p, p]
        self.lib.shade_pixels.restype = None
        self.lib.omp_threads.restype = ctypes.c_int
        self.threads = int(self.lib.omp_threads())

    def __call__(self, position_planes, normal_planes, material_id, lights, products, materials,
                 background, out=None):
        pos = np.ascontiguousarray(position_planes, np.float32).reshape(3, -1)
        nrm = np.ascontiguousarray(normal_planes, np.float32).reshape(3, -1)
        mat = np.ascontiguousarray(material_id, np.int32).reshape(-1)
        lights = np.ascontiguousarray(lights, np.float32)
        products = np.ascontiguousarray(products, np.float32)
        materials = np.ascontiguousarray(materials, np.float32)
        n_lights = products.shape[1] if products.ndim == 3 else 1
        n = mat.size
        if out is None:
            out = np.empty((n, 4), np.float32)
        bg = [float(c) for c in background]
        self.lib.shade_pixels(n, pos.ctypes.data, nrm.ctypes.data, mat.ctypes.data, *bg, n_lights,
                              lights.ctypes.data, products.ctypes.data, materials.ctypes.data,
                              out.ctypes.data)
        return out
