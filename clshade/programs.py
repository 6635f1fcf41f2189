"""OpenCL program variants: located, built once per process, kernels kept.

Kernel sources live in ``kernels/`` (inside the installed package, or at the
top of a source checkout) and are compiled with ``-I`` pointing there, after
the prelude clshade.abi generates (record offsets, contract constants,
parameter lists).  Each variant is keyed by (context, source file, build
options); pyopencl makes a new ``cl.Kernel`` on every ``program.name`` access,
so the kernels are created once here, with their scalar argument types
declared (clshade.abi.KERNELS), and reused.
"""
from __future__ import annotations

import hashlib
import os
import threading
from collections import OrderedDict
from pathlib import Path

import pyopencl as cl

from . import abi
from .errors import KernelBuildError, PrecisionError, ValidationError
from .settings import PRECISIONS, SPECULAR_MODELS  # noqa: F401 - re-exported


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


#: Variants a ProgramCache keeps by default.  Each holds several MiB of
#: compiled code (about 7 MiB for a many-light variant on PoCL), and a scene
#: with a new light count needs a new variant: unbounded, forty light counts
#: took a process from 227 to 511 MiB.
MAX_VARIANTS = 32


class ProgramCache:
    """Built programs and their kernels for one context, shared by a Renderer.

    target: the device's kernel paths (clshade.target.Target; None: chosen
    from the device), whose options go into every build.  max_variants: how
    many variants it keeps (settable); beyond, the least recently used is
    dropped, and built again if it is asked for again (PoCL's own disk cache
    then makes that quick)."""

    def __init__(self, context: cl.Context, target=None, max_variants: int = MAX_VARIANTS):
        from .target import Target
        self.context = context
        self.device = context.devices[0]
        # the device's paths (clshade.target): their options go into every build
        self.target = Target.for_device(self.device) if target is None else target
        self._folder = kernel_dir()
        self._digest = _sources_digest(self._folder)
        self._kernels: OrderedDict = OrderedDict()      # least recently used first
        self._lock = threading.Lock()
        self.max_variants = max_variants
        self.builds = 0          # how many programs this cache compiled (the tests read it)

    @property
    def max_variants(self) -> int:
        return self._max_variants

    @max_variants.setter
    def max_variants(self, value: int) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValidationError(f"max_variants: expected a positive integer, got {value!r}")
        with self._lock:
            self._max_variants = value
            self._evict()

    def _evict(self) -> None:
        # kernels of a dropped variant that a frame still holds stay alive until it is done
        while len(self._kernels) > self._max_variants:
            self._kernels.popitem(last=False)

    def supports_double(self) -> bool:
        return self.target.fp64

    def variants(self) -> list:
        """(source file, build options) of every variant built so far."""
        with self._lock:
            return list(self._kernels)

    def kernels(self, source: str, options: tuple) -> dict:
        """{name: cl.Kernel} of kernels/<source> built with options (cached)."""
        key = (source, options)
        with self._lock:
            found = self._kernels.get(key)
            if found is None:
                found = self._kernels[key] = self.build(source, (self._folder / source).read_text(), options)
                self._evict()
            else:
                self._kernels.move_to_end(key)
            return found

    def build(self, name: str, text: str, options: tuple) -> dict:
        """{name: cl.Kernel} of OpenCL source text (compiled after clshade.abi's
        prelude, with kernels/ on the include path), not cached.  Kernels that
        clshade.abi declares get their scalar argument types."""
        if "-DCLSHADE_DOUBLE" in options and not self.supports_double():
            has_fp64 = "cl_khr_fp64" in self.device.extensions.split()
            why = ("this Renderer's target has fp64=False" if has_fp64 else
                   f"{self.device.name.strip()} does not support it")
            raise PrecisionError(f"precision='double' needs cl_khr_fp64, and {why}; use precision='float'")
        # -w: many-light variants fully unroll their light loops, and from about
        # 30 lights clang reports "loop not unrolled" for some, which is no
        # fault (the loop runs as a loop); CLSHADE_KERNEL_WARNINGS=1 shows them
        quiet = () if os.environ.get("CLSHADE_KERNEL_WARNINGS") else ("-w",)
        full = (("-I", str(self._folder), f"-DCLSHADE_SOURCES={self._digest}") + quiet + self.target.options()
                + tuple(options))
        program = cl.Program(self.context, abi.header() + text)
        try:
            program.build(options=list(full))
            # kernels are made here too: some runtimes link a kernel's calls
            # only when it is created, and report failures then
            kernels = program.all_kernels()
        except cl.Error as exc:
            try:
                log = program.get_build_info(self.device, cl.program_build_info.LOG)
            except cl.Error:
                log = str(exc)
            raise KernelBuildError(
                f"building {name} for {self.device.name.strip()} failed\n"
                f"options: {' '.join(full)}\nbuild log:\n{log.strip() or exc}\n"
                f"(clshade.Target.for_device chose this device's kernel path; "
                f"Renderer(target=...) overrides it)") from None
        except (KeyError, OSError) as exc:
            # pyopencl keeps built programs and its argument handlers in the user cache folder;
            # where that cannot be written it fails with an OSError, or a KeyError (it looks up
            # PYOPENCL_CACHE_FAILURE_FATAL unguarded), neither of which says what to do
            if isinstance(exc, KeyError):
                if "PYOPENCL_CACHE_FAILURE_FATAL" not in str(exc):
                    raise
                while isinstance(exc, KeyError) and exc.__context__ is not None:
                    exc = exc.__context__           # the cache's own failure, which pyopencl was handling
            raise KernelBuildError(
                f"building {name}: pyopencl could not use its cache folder ({type(exc).__name__}: {exc}). "
                "pyopencl keeps built kernels under the user cache folder (~/.cache, or $XDG_CACHE_HOME): "
                "make it writable, point XDG_CACHE_HOME at a writable folder, or set PYOPENCL_NO_CACHE=1 "
                "to build without that cache (each process then builds its kernels again)") from exc
        if not kernels and "__kernel" in text:
            # seen with PoCL 3.0 on an AVX-512 CPU it compiles for as an older one (kernel-library
            # functions built for AVX-512 in its kernels): programs built fresh, or loaded from its
            # kernel cache, reported a good build and held no kernels
            try:
                log = program.get_build_info(self.device, cl.program_build_info.LOG).strip()
            except cl.Error:
                log = ""
            raise KernelBuildError(
                f"building {name} for {self.device.name.strip()}: the runtime reported success but made "
                f"none of its kernels\noptions: {' '.join(full)}\nbuild log:\n{log or '(empty)'}\n"
                f"(a runtime's kernel cache may hold a failed build: PoCL keeps it in ~/.cache/pocl; "
                f"Renderer(target=...) chooses another kernel path: {self.target.describe()})")
        self.builds += 1
        real = abi.real_dtype("double" if "-DCLSHADE_DOUBLE" in options else "float")
        found = {}
        for kernel in kernels:
            if kernel.function_name in abi.KERNELS:
                kernel.set_scalar_arg_dtypes(abi.scalar_dtypes(kernel.function_name, real))
            found[kernel.function_name] = kernel
        return found
