"""Making OpenCL runtimes installed from PyPI visible to the ICD loader.

Intel's oneAPI OpenCL CPU runtime installs from PyPI (``pip install
clshade[intel]``: intel-opencl-rt and intel-cmplr-lib-rt), but the .icd
file it ships (``<prefix>/etc/OpenCL/vendors/intel-cpu.icd``) names a
placeholder path that conda's post-link script would have replaced, and the
ICD loader does not look in ``<prefix>/etc`` anyway.  So
:func:`register_intel_cpu` (called once when clshade.device is imported)
adds the runtime's library to ``OCL_ICD_FILENAMES``, which both ICD loaders
(ocl-icd, which pyopencl's wheels bundle, and Khronos') read at their first
platform enumeration, in addition to the vendors folder: nothing is written
to disk, and no other platform is hidden (``OCL_ICD_VENDORS`` would replace
``/etc/OpenCL/vendors``).

Why at import and not a command that writes a file: a wheel cannot run
code on installation, and a fixed .icd file would have to go into another
package's folder or /etc.  The side effect is one environment variable of
this process (inherited by its children), set only when intel-opencl-rt is
installed in the running environment and neither OCL_ICD_FILENAMES nor an
.icd file the loader reads already names the runtime.  It
takes effect only if no OpenCL platform was enumerated before clshade was
imported.  ``CLSHADE_REGISTER_INTEL=0`` turns it off.
"""
from __future__ import annotations

import os
from pathlib import Path

#: The environment variable that turns the registration off ("0").
SWITCH = "CLSHADE_REGISTER_INTEL"
_LIBRARY = "libintelocl.so"


def _distribution_file(dist: str, name: str) -> Path | None:
    """The installed file of distribution dist whose path ends with name, or None."""
    from importlib import metadata
    try:
        files = metadata.distribution(dist).files or []
    except metadata.PackageNotFoundError:
        return None
    for f in files:
        if str(f).endswith(name):
            path = Path(metadata.distribution(dist).locate_file(f)).resolve()
            return path if path.is_file() else None
    return None


def _icd_paths(icd: Path) -> list:
    try:
        return [line.strip() for line in icd.read_text().splitlines() if line.strip()]
    except OSError:
        return []


def _vendor_folders() -> list:
    """The folders of .icd files the loader reads besides pyopencl's own."""
    folders = [os.environ.get("OCL_ICD_VENDORS") or os.environ.get("OPENCL_VENDOR_PATH") or "/etc/OpenCL/vendors"]
    try:
        import pyopencl
        folders.append(str(Path(pyopencl.__file__).parent / ".libs"))
    except ImportError:
        pass
    return [Path(f) for f in folders]


def _already_known(library: Path) -> bool:
    """Whether the loader will find library without help: named in
    OCL_ICD_FILENAMES or by an .icd file it reads."""
    listed = [p for p in os.environ.get("OCL_ICD_FILENAMES", "").split(":") if p]
    if any(Path(p).name.startswith(_LIBRARY) for p in listed):
        return True
    for folder in _vendor_folders():
        if folder.is_file():
            icds = [folder]
        elif folder.is_dir():
            icds = sorted(folder.glob("*.icd"))
        else:
            continue
        for icd in icds:
            for path in _icd_paths(icd):
                if Path(path).name.startswith(_LIBRARY) and (not os.path.isabs(path) or os.path.isfile(path)):
                    return True
    return False


def intel_cpu_library() -> Path | None:
    """libintelocl.so of the intel-opencl-rt distribution installed here, or None."""
    return _distribution_file("intel-opencl-rt", _LIBRARY)


def register_intel_cpu() -> Path | None:
    """Add Intel's CPU runtime from PyPI to OCL_ICD_FILENAMES when it needs
    it (see the module docstring); returns the library registered, or None."""
    if os.environ.get(SWITCH, "1") == "0":
        return None
    library = intel_cpu_library()
    if library is None or _already_known(library):
        return None
    listed = [p for p in os.environ.get("OCL_ICD_FILENAMES", "").split(":") if p]
    os.environ["OCL_ICD_FILENAMES"] = ":".join(listed + [str(library)])
    return library
