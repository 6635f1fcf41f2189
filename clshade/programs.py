"""OpenCL program variants: located, built once per process, kernels kept.

Kernel sources live in ``kernels/`` (inside the installed package, or at the
top of a source checkout) and are compiled with ``-I`` pointing there.  Each
variant is keyed by (context, source file, build options); pyopencl makes a
new ``cl.Kernel`` on every ``program.name`` access, so the kernels are created
once here and reused.
"""
from __future__ import annotations

import hashlib
import threading
from pathlib import Path

import pyopencl as cl

from .errors import KernelBuildError, PrecisionError

PRECISIONS = ("float", "double", "fast")
SPECULAR_MODELS = ("blinn", "phong")
#: Where the viewer is for the specular term: "local" (E = normalize(-p), the
#: eye at the origin: perspective cameras) or "infinite" (E = (0, 0, 1) at
#: every point: orthographic cameras, whose view rays are parallel; GL's
#: non-local viewer).  Built as -DVIEWER_AT_INFINITY.
VIEWERS = ("local", "infinite")


def kernel_dir() -> Path:
    """The folder holding lighting.h and the .cl files."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "kernels", here.parent / "kernels"):
        if (candidate / "lighting.h").is_file():
            return candidate
    raise FileNotFoundError(f"clshade kernels not found next to {here}; the installation is incomplete")


def _sources_digest(folder: Path) -> str:
    """Hash of every kernel source, passed as a define so that no binary cache
    (PoCL's keys on source and options) can serve a build of an old header."""
    h = hashlib.sha1()
    for path in sorted(folder.glob("*.[ch]*")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def build_options(precision: str = "float", specular: str = "blinn", toon: bool = False,
                  defines: tuple = ()) -> tuple:
    """Compiler options for one variant of the lighting kernels.

    precision: float (IEEE float32 maths), double (cl_khr_fp64) or fast
    (float with -cl-fast-relaxed-math).  -cl-denorms-are-zero is never used:
    PoCL computes wrong pow() with it."""
    opts = []
    if precision == "double":
        opts.append("-DCLSHADE_DOUBLE")
    elif precision == "fast":
        opts += ["-cl-fast-relaxed-math", "-DCLSHADE_FAST"]
    if specular == "phong":
        opts.append("-DSPECULAR_PHONG")
    if toon:
        opts.append("-DTOON")
    opts += [f"-D{d}" for d in defines]
    return tuple(opts)


class ProgramCache:
    """Built programs and their kernels for one context, shared by a Renderer."""

    def __init__(self, context: cl.Context):
        self.context = context
        self.device = context.devices[0]
        self._folder = kernel_dir()
        self._digest = _sources_digest(self._folder)
        self._kernels: dict = {}
        self._lock = threading.Lock()
        self.builds = 0          # how many programs this cache compiled (tests and the plan read it)

    def supports_double(self) -> bool:
        return bool(self.device.double_fp_config) or "cl_khr_fp64" in self.device.extensions

    def kernels(self, source: str, options: tuple) -> dict:
        """{name: cl.Kernel} of kernels/<source> built with options (cached)."""
        key = (source, options)
        with self._lock:
            found = self._kernels.get(key)
            if found is not None:
                return found
            if "-DCLSHADE_DOUBLE" in options and not self.supports_double():
                raise PrecisionError(
                    f"precision='double' needs cl_khr_fp64, which {self.device.name.strip()} "
                    f"does not support; use precision='float'")
            path = self._folder / source
            full = ("-I", str(self._folder), f"-DCLSHADE_SOURCES={self._digest}") + tuple(options)
            program = cl.Program(self.context, path.read_text())
            try:
                program.build(options=list(full))
            except cl.Error as exc:
                try:
                    log = program.get_build_info(self.device, cl.program_build_info.LOG)
                except cl.Error:
                    log = str(exc)
                raise KernelBuildError(
                    f"building {path.name} for {self.device.name.strip()} failed\n"
                    f"options: {' '.join(full)}\nbuild log:\n{log.strip() or exc}") from None
            self.builds += 1
            found = {k.function_name: k for k in program.all_kernels()}
            self._kernels[key] = found
            return found
