"""Choosing the OpenCL device.

Order of preference: an explicit ``device`` argument (a ``pyopencl.Device`` or a
substring of a platform or device name), then the ``CLSHADE_DEVICE``
environment variable (the same substring), then pyopencl's own
``PYOPENCL_CTX``, then PoCL's CPU device, then the first device found that
is not a simulator (Oclgrind checks every access, far too slowly to be a
default), then any device.

Importing this module registers Intel's CPU runtime from PyPI with the ICD
loader when it is installed (clshade.icd: one environment variable, before
the first platform enumeration).
"""
from __future__ import annotations

import os

import pyopencl as cl

from .errors import NoOpenCLError, ValidationError
from .icd import register_intel_cpu

# before anything enumerates platforms: the ICD loader reads its environment once
register_intel_cpu()

HOW_TO_GET_OPENCL = (
    "Install an OpenCL platform: `pip install pocl-binary-distribution` (PoCL, a CPU "
    "device, Linux x86-64), or your system's ICD (Debian: `apt install pocl-opencl-icd`; "
    "GPU vendors ship their own).  `clshade devices` lists what is found.")


def platforms() -> list:
    """All OpenCL platforms, or NoOpenCLError with instructions when there are none."""
    try:
        found = cl.get_platforms()
    except cl.Error as exc:   # the ICD loader reports "no platforms" as an error
        raise NoOpenCLError(f"No OpenCL platform found ({exc}). {HOW_TO_GET_OPENCL}") from None
    if not found:
        raise NoOpenCLError(f"No OpenCL platform found. {HOW_TO_GET_OPENCL}")
    return found


def all_devices() -> list:
    """Every device of every platform, as a flat list of pyopencl.Device."""
    out = []
    for p in platforms():
        try:
            out.extend(p.get_devices())
        except cl.Error:      # a platform with no devices of any type
            continue
    if not out:
        raise NoOpenCLError(f"OpenCL platforms exist but expose no device. {HOW_TO_GET_OPENCL}")
    return out


def kind(device) -> str:
    """The device's type in a word: simulator (Oclgrind, which reports every
    type bit), CPU, GPU, accelerator or other."""
    if is_simulator(device):
        return "simulator"
    for name in ("CPU", "GPU", "ACCELERATOR"):
        if device.type & getattr(cl.device_type, name):
            return name if name != "ACCELERATOR" else "accelerator"
    return "other"


def describe(device) -> str:
    """One line: device name, type, platform and driver version."""
    kind_ = kind(device)
    return (f"{device.name.strip()} [{kind_}] on {device.platform.name.strip()} "
            f"({device.platform.version.strip()}; driver {device.driver_version.strip()})")


def _matches(device, text: str) -> bool:
    text = text.lower()
    return text in device.name.lower() or text in device.platform.name.lower()


def find_device(device=None):
    """Resolve the device argument (None, pyopencl.Device or name substring) to a pyopencl.Device."""
    if isinstance(device, cl.Device):
        return device
    if device is None:
        device = os.environ.get("CLSHADE_DEVICE") or None
    if device is None and os.environ.get("PYOPENCL_CTX"):
        try:
            return cl.create_some_context(interactive=False).devices[0]
        except (cl.Error, RuntimeError, ValueError, IndexError) as exc:    # pyopencl's own, for a bad choice
            listing = "\n  ".join(describe(d) for d in all_devices())
            raise NoOpenCLError(f"PYOPENCL_CTX={os.environ['PYOPENCL_CTX']!r} names no OpenCL device "
                                f"({str(exc).strip() or type(exc).__name__}); set it to PLATFORM:DEVICE "
                                f"indices, or unset it. Available:\n  {listing}") from None
    devices = all_devices()
    if device is not None:
        if not isinstance(device, str):
            raise TypeError(f"device: expected None, a pyopencl.Device or a name substring, got {type(device).__name__}")
        if not device.strip():      # "" is in every name: it would pick whichever device comes first
            raise ValidationError("device: expected a device or platform name substring (see `clshade devices`), "
                                  "got an empty name; None chooses the default")
        hits = [d for d in devices if _matches(d, device)]
        if not hits:
            # one line: the command line prints errors on one line
            listing = "; ".join(f"{d.name.strip()!r} on {d.platform.name.strip()!r}" for d in devices)
            raise NoOpenCLError(f"device: no OpenCL device or platform name contains {device!r}; "
                                f"the devices here are {listing} (see `clshade devices`)")
        return hits[0]
    pocl_cpu = [d for d in devices if "portable computing language" in d.platform.name.lower()
                and d.type & cl.device_type.CPU]
    return (pocl_cpu or [d for d in devices if not is_simulator(d)] or devices)[0]


def is_simulator(device) -> bool:
    """Whether device is a simulator (Oclgrind), not hardware: never a default, never benchmarked."""
    return "oclgrind" in device.platform.name.lower()
