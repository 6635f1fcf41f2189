"""What differs between OpenCL devices, in one place: the target description.

A :class:`Target` says how clshade drives one device: whether buffers wrap
host memory, whether double precision is there, how many points a lighting
work-item shades, which of the kernels' device paths to compile and the
work-group size.  :meth:`Target.for_device` chooses it from the device;
callers override any field (``Renderer(device, target=Target.for_device(d)
.replace(points_per_item=1))``), and tests and the benchmark choose kernel
paths only through it.

Kernel paths (kernels/lighting.h):

- ``portable=False``: the PoCL 3.0 path.  PoCL 3.0's library ``sqrt``,
  ``fabs``, ``vload8``, ``vload4`` and ``vstore4`` are out-of-line calls that
  spill every vector register, so the kernels use clang builtins and
  element loads instead.
- ``portable=True``: OpenCL's own ``sqrt``, ``fabs``, ``vload``/``vstore``
  (``-DCLSHADE_PORTABLE``), for every other device.  Oclgrind needs it: it
  cannot link the ``llvm.sqrt`` intrinsics the builtins become.
- ``stream_stores``: the pixel kernels write the colour image with
  non-temporal stores (``-DCLSHADE_STREAM_STORES``; clang's
  ``__builtin_nontemporal_store``, where the compiler is clang and a
  work-item stores 16 points or more): whole cache lines to memory, without
  reading them first or evicting the G-buffer from the cache.  The image is
  the same bit for bit.
- ``pow``: float powers with clshade's own log2/exp2 polynomials
  (``"poly"``; PoCL's ``pow`` is a scalar library call, about 40 times
  slower) or OpenCL's ``powr`` (``"powr"``, ``-DCLSHADE_POWR``).  Double
  precision always uses ``pow``.

The choices per device were made by measurement (docs/devices.md).
``python -m bench`` measures them again on each device before its suites
(bench/tuning.py: the default against alternatives one field away) and
records the candidates' times, the fastest and the target the suites ran
with in the device's results file.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from .errors import ValidationError

#: Points per lighting work-item the kernels are written for (lighting.h's VW).
POINTS_PER_ITEM = (1, 4, 8, 16)
#: Float power functions (see the module docstring).
POWS = ("poly", "powr")
#: Work-items a launch is rounded up to (whole work-groups of any size up to this divide it).
LAUNCH_MULTIPLE = 64


def host_has_avx512() -> bool:
    """Whether this machine's CPU has AVX-512 (avx512f in /proc/cpuinfo's
    flags; False where there is no /proc/cpuinfo)."""
    global _AVX512
    if _AVX512 is None:
        try:
            with open("/proc/cpuinfo") as fh:
                _AVX512 = any(line.startswith("flags") and "avx512f" in line.split() for line in fh)
        except OSError:
            _AVX512 = False
    return _AVX512


_AVX512 = None

# CPUs LLVM 14 (PoCL 3.0's) compiles for with AVX-512
_AVX512_CPU_NAMES = ("skylake-avx512", "cascadelake", "cooperlake", "cannonlake", "icelake-client",
                     "icelake-server", "tigerlake", "sapphirerapids", "rocketlake", "alderlake-avx512", "knl", "knm")


def pocl_avx512_mismatch(device) -> bool:
    """Whether device is PoCL's CPU device on an AVX-512 machine whose CPU PoCL's
    LLVM compiles for as one without AVX-512 (the CPU name at the end of the
    device's version, "... HSTR: pthread-x86_64-unknown-linux-gnu-znver3" on
    an AMD Zen 4, which LLVM 14 does not know).  PoCL then links kernel-library
    functions built for AVX-512 into kernels compiled without it, and some
    kernels break (Target.build_problem)."""
    import pyopencl as cl
    if runtime(device) != "pocl" or not device.type & cl.device_type.CPU or not host_has_avx512():
        return False
    cpu = str(getattr(device, "version", "")).strip().rsplit("-", 1)[-1].lower()
    return cpu not in _AVX512_CPU_NAMES


def runtime(device) -> str:
    """Which OpenCL implementation runs device: 'pocl', 'intel-cpu', 'oclgrind' or 'other'."""
    import pyopencl as cl
    platform = device.platform.name.lower()
    if "portable computing language" in platform or platform.startswith("pocl"):
        return "pocl"
    if "oclgrind" in platform:
        return "oclgrind"
    if "intel" in platform and device.type & cl.device_type.CPU:
        return "intel-cpu"
    return "other"


@dataclass(frozen=True)
class Target:
    """How clshade drives one OpenCL device.

    zero_copy: buffers wrap the host arrays (CL_MEM_USE_HOST_PTR) instead of
    copying (right for CPU devices, which work on host memory).
    fp64: the device runs double precision (precision='double').
    points_per_item: 4, 8 or 16 (explicit SIMD, float4/8/16; for CPU
    devices whose vectoriser gives up on the lighting loop or does worse
    with it than with explicit vectors) or 1 (scalar work-items, which the
    device spreads over its lanes itself).  Small point sets and tiled
    frames whose rows would split a work-item between tiles use 8 (a
    target of 16) or 1 instead, double precision 1 (Renderer.vector_width).
    portable: OpenCL's own sqrt/fabs/vload/vstore (True) or the PoCL 3.0
    path of clang builtins and element loads (False).
    pow: "poly" (clshade's log2/exp2) or "powr" (OpenCL's powr) for float powers.
    stream_stores: the colour image written with non-temporal stores (see the module docstring).
    work_group: local work size of every launch, or None (the runtime decides).
    defines: extra preprocessor defines ("NAME" or "NAME=VALUE") for every program.
    name: what the description was made for (shown by describe())."""
    zero_copy: bool = True
    fp64: bool = True
    points_per_item: int = 1
    portable: bool = True
    pow: str = "poly"
    stream_stores: bool = False
    work_group: int | None = None
    defines: tuple = ()
    name: str = "custom"

    def __post_init__(self):
        for flag in ("zero_copy", "fp64", "portable", "stream_stores"):
            if not isinstance(getattr(self, flag), bool):
                raise ValidationError(f"target.{flag}: expected True or False, got {getattr(self, flag)!r}")
        if self.points_per_item not in POINTS_PER_ITEM:
            raise ValidationError(f"target.points_per_item: expected one of {POINTS_PER_ITEM}, "
                                  f"got {self.points_per_item!r}")
        if self.pow not in POWS:
            raise ValidationError(f"target.pow: expected one of {POWS}, got {self.pow!r}")
        wg = self.work_group
        if wg is not None and (not isinstance(wg, int) or isinstance(wg, bool) or wg < 1
                               or LAUNCH_MULTIPLE % wg):
            raise ValidationError(f"target.work_group: expected None or a divisor of {LAUNCH_MULTIPLE}, got {wg!r}")
        if not isinstance(self.defines, tuple) or not all(
                isinstance(d, str) and d and " " not in d and not d.startswith("-") for d in self.defines):
            raise ValidationError(f"target.defines: expected a tuple of 'NAME' or 'NAME=VALUE' strings, "
                                  f"got {self.defines!r}")

    @classmethod
    def for_device(cls, device) -> "Target":
        """The description clshade uses for device unless told otherwise."""
        import pyopencl as cl
        is_cpu = bool(device.type & cl.device_type.CPU)
        fp64 = bool(device.double_fp_config) or "cl_khr_fp64" in device.extensions
        kind = runtime(device)
        if kind == "pocl":
            # PoCL 3.0: its vectoriser gives up on the lighting loop (explicit
            # vectors instead), and its library calls spill (the PoCL 3.0 path).
            # The width, measured (bench/tuning.py, every bench run; docs/devices.md):
            # float16 lit 8 lights in 0.73-0.95x the time of float8 on a CPU with
            # 16-float vectors (AVX-512), and 1, 8 and 64 lights in 0.58, 0.77 and
            # 0.96x on one with 8-float vectors (AVX2, AMD EPYC), for a build about
            # 5% longer; float8 where the vectors are narrower (not measured)
            width = 16 if int(getattr(device, "native_vector_width_float", 0) or 0) >= 8 else 8
            # Work-groups of 64 on its CPU device: PoCL runs a work-group as a loop on one worker
            # thread and keeps per-work-item data on that thread's stack, and at the sizes it picks
            # itself (4064 work-items for a 1920x1080 frame) the portable path's 16-point kernels
            # overflowed the 8 MB stack (a segmentation fault on an AVX2 CPU).  64 was also faster:
            # 0.88-0.97x of the runtime's choice on an AVX-512 Xeon (the bench's tuning, three runs),
            # 0.86-0.99x for whole frames' shading on an AMD EPYC (docs/devices.md).
            # Streaming stores of the colour image on its CPU device: a 1920x1080 frame of the
            # specialise suite's sphere (1 point light) in 0.92x the kernel time (uber and
            # specialised kernels alike) and about 0.96x the frame time, on an AMD EPYC (AVX2)
            # with PoCL 3.0 (docs/devices.md)
            return cls(zero_copy=is_cpu, fp64=fp64, points_per_item=width if is_cpu else 1, portable=False,
                       stream_stores=is_cpu, work_group=64 if is_cpu else None,
                       name="pocl-cpu" if is_cpu else "pocl")
        if kind == "intel-cpu":
            # Intel's CPU runtime, measured (docs/devices.md; bench/tuning.py
            # measures it again on every bench run): 16 points per work-item
            # (float16, 512-bit vectors on AVX-512 machines) light 8 lights in
            # about 0.8x the time of 8 points and 0.7x that of scalar
            # work-items (which it vectorises 16 wide itself); the portable
            # path is about 3x faster than the PoCL 3.0 one at that width,
            # powr about 1.4x slower than the polynomial; no work-group size helps
            return cls(zero_copy=True, fp64=fp64, points_per_item=16, portable=True, pow="poly",
                       name="intel-cpu")
        if kind == "oclgrind":
            # a simulator: the portable path (it cannot link LLVM intrinsics),
            # scalar work-items, copies (every access is checked either way)
            # (lane-wise colour stores at 4 points or more: its uninitialised-value check
            # crashes on, or misreports, the transposing shuffles; kernels/lighting.h)
            return cls(zero_copy=False, fp64=fp64, points_per_item=1, portable=True,
                       defines=("CLSHADE_LANEWISE_STORES",), name="oclgrind")
        return cls(zero_copy=is_cpu, fp64=fp64, points_per_item=1, portable=True,
                   name="cpu" if is_cpu else "gpu")

    def build_problem(self, device) -> str | None:
        """Why this target's kernels cannot be trusted on device, where that is
        known before building (None: nothing is known against it).  On PoCL's
        CPU device of an AVX-512 machine that PoCL compiles for as a CPU
        without AVX-512 (pocl_avx512_mismatch; seen on an AMD EPYC, Zen 4,
        which PoCL 3.0's LLVM 14 calls znver3), kernels calling the vector
        functions of its kernel library, built for AVX-512, break, and these
        targets are refused (measured there, each build in a process of its
        own, fresh and from PoCL's cache; docs/devices.md):

        - the portable path at 16 points: the compiler aborts the process
          ("LLVM ERROR: Cannot emit physreg copy instruction"), and from the
          cache the program holds no kernels;
        - the portable path with fp64: its double-precision Phong and toon
          frames come out wrong (1.88 off in a colour channel, no error), at
          every width (double runs 1 point per work-item);
        - pow="powr" at 16 points: the build does not finish within minutes.

        The portable path's float and fast frames at 1 and 8 points per
        work-item (powr too) build and are the PoCL 3.0 path's frames (bit for
        bit with the polynomial pow), so a portable target with fp64=False and
        points_per_item 1, 4 or 8 is allowed.  The PoCL 3.0 path (clang
        builtins and vector conversions), which Target.for_device chooses
        there, builds at every width and agrees with the reference."""
        if not pocl_avx512_mismatch(device):
            return None
        why = []
        if self.portable and self.points_per_item == 16:
            why.append("portable=True with points_per_item=16 cannot be built (the compiler aborts the process: "
                       "'Cannot emit physreg copy instruction'); use points_per_item=8 or 1")
        if self.portable and self.fp64:
            why.append("portable=True with fp64=True gives wrong double-precision frames (Phong and toon off by up "
                       "to 1.88 in a colour channel, with no error); set fp64=False (float and fast frames only)")
        if not self.portable and self.pow == "powr" and self.points_per_item == 16:
            why.append("points_per_item=16 with pow='powr' cannot be built (the compiler does not finish); use "
                       "points_per_item=8, or pow='poly'")
        if not why:
            return None
        return ("PoCL 3.0 compiles for this AVX-512 CPU as one without AVX-512, and links its kernel library's "
                "AVX-512 functions into the kernels: " + "; ".join(why) + ". Target.for_device's target there "
                "(the PoCL 3.0 path, portable=False, pow='poly') builds at every width and is right")

    def replace(self, **changes) -> "Target":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def options(self) -> tuple:
        """The compiler options every program is built with on this target."""
        out = []
        if self.portable:
            out.append("-DCLSHADE_PORTABLE")
        if self.pow == "powr":
            out.append("-DCLSHADE_POWR")
        if self.stream_stores:
            out.append("-DCLSHADE_STREAM_STORES")
        return tuple(out) + tuple(f"-D{d}" for d in self.defines)

    def describe(self) -> str:
        """One line: the fields that matter."""
        return (f"{self.name}: {self.points_per_item} point{'s' if self.points_per_item > 1 else ''} per "
                f"work-item, {'portable' if self.portable else 'PoCL 3.0'} path, pow={self.pow}, "
                f"work-group {self.work_group or 'runtime'}, {'zero-copy' if self.zero_copy else 'copies'}, "
                f"{'streaming' if self.stream_stores else 'plain'} image stores, "
                f"fp64 {'yes' if self.fp64 else 'no'}"
                + (f", defines {' '.join(self.defines)}" if self.defines else ""))

    def as_dict(self) -> dict:
        """The fields, for results files."""
        return {**dataclasses.asdict(self), "defines": list(self.defines)}
