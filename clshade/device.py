"""Choosing the OpenCL device.

Order of preference: an explicit ``device`` argument (a ``pyopencl.Device`` or a
substring of a platform or device name), then the ``CLSHADE_DEVICE``
environment variable (the same substring), then pyopencl's own
``PYOPENCL_CTX``, then PoCL's CPU device, then the first device found.
"""
from __future__ import annotations

import os

import pyopencl as cl

from .errors import NoOpenCLError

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


def describe(device) -> str:
    """One line: device name, type, platform and driver version."""
    kind = cl.device_type.to_string(device.type)
    return (f"{device.name.strip()} [{kind}] on {device.platform.name.strip()} "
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
        return cl.create_some_context(interactive=False).devices[0]
    devices = all_devices()
    if device is not None:
        if not isinstance(device, str):
            raise TypeError(f"device: expected None, a pyopencl.Device or a name substring, got {type(device).__name__}")
        hits = [d for d in devices if _matches(d, device)]
        if not hits:
            # one line: the command line prints errors on one line
            listing = "; ".join(f"{d.name.strip()!r} on {d.platform.name.strip()!r}" for d in devices)
            raise NoOpenCLError(f"device: no OpenCL device or platform name contains {device!r}; "
                                f"the devices here are {listing} (see `clshade devices`)")
        return hits[0]
    pocl_cpu = [d for d in devices if "portable computing language" in d.platform.name.lower()
                and d.type & cl.device_type.CPU]
    return (pocl_cpu or devices)[0]
