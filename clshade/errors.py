"""Exceptions raised by clshade.

Bad input raises :class:`ValidationError` (a ``ValueError``) naming the argument
and what was expected, before any kernel runs.  Device problems raise
:class:`DeviceError` subclasses with a message that says what to do.
"""


class ValidationError(ValueError):
    """An argument has the wrong shape, dtype, range or is not finite."""


class DeviceError(RuntimeError):
    """Base class for OpenCL device problems."""


class NoOpenCLError(DeviceError):
    """No OpenCL platform or no matching device was found."""


class KernelBuildError(DeviceError):
    """An OpenCL program failed to build; the message holds the build log."""


class PrecisionError(DeviceError):
    """The device cannot run the requested precision (e.g. no cl_khr_fp64)."""
