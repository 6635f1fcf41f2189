"""Writing output files whole or not at all, and never through links.

Every file clshade writes (PNGs, scene files and their meshes, timings.json)
goes through :func:`replacing`: the content is written to a new temporary
file in the target's folder (created exclusively, so nothing else's file
is opened), flushed to disk, then renamed over the target with
``os.replace``, which is atomic on one file system.  An interruption
(KeyboardInterrupt, SIGTERM turned into SystemExit by the command line), a
full disk or any other failure leaves the old file as it was and removes
the temporary file.  A target that is a symbolic link is refused: writing
through it would change the file it points to.
"""
from __future__ import annotations

import os
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

from .errors import ValidationError


def check_target(path, name: str = "path") -> Path:
    """path as a Path, once it is known to be writable as a regular file:
    ValidationError for an empty name, a directory, a symbolic link (even
    a dangling one) or anything else that is not a regular file (a FIFO, a
    socket, a device: replacing one with a file would break whatever uses
    it); FileNotFoundError for a folder that does not exist."""
    if not isinstance(path, (str, os.PathLike)):
        raise ValidationError(f"{name}: expected a file path, got {type(path).__name__}")
    text = os.fspath(path)
    if text in ("", "-"):
        raise ValidationError(f"{name}: expected a file name, got {text!r}")
    if text.endswith(("/", os.sep)):         # a folder's name: Path would drop the slash and write a file
        raise ValidationError(f"{name}: expected a file name, got the folder name {text!r}")
    p = Path(path)
    if p.is_symlink():
        raise ValidationError(f"{name}: {str(p)!r} is a symbolic link; clshade does not write through links "
                              "(remove it or choose another name)")
    if p.is_dir():
        raise ValidationError(f"{name}: {str(p)!r} is a directory; expected a file name")
    if p.exists() and not p.is_file():
        raise ValidationError(f"{name}: {str(p)!r} exists and is not a regular file (a FIFO, socket or device); "
                              "expected a file name")
    if not p.parent.is_dir():
        raise FileNotFoundError(f"{name}: folder does not exist: {str(p.parent)!r}")
    if not os.access(p.parent, os.W_OK | os.X_OK):      # said before anything is rendered to write there
        raise PermissionError(f"{name}: cannot write in folder {str(p.parent)!r}")
    return p


_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process's umask, read without changing it where the system says
    it (Linux: /proc/self/status).  Elsewhere it can only be read by setting
    it and setting it back; that pair runs under a lock, since two threads
    interleaving it would leave the umask at 0 for the rest of the process."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    with _UMASK_LOCK:
        umask = os.umask(0o077)
        os.umask(umask)
    return umask


def _mode_for(target: Path) -> int:
    """Permission bits the new file gets: the old file's, else 0o666 less the umask."""
    try:
        return target.stat().st_mode & 0o7777
    except FileNotFoundError:
        return 0o666 & ~current_umask()


@contextmanager
def replacing(path, name: str = "path"):
    """Context manager: yields the Path of a new, empty temporary file beside
    path (same suffix, so writers that go by the extension pick the format);
    on a clean exit it is flushed to disk and renamed over path, on any
    exception (KeyboardInterrupt included) it is removed and path is left as
    it was."""
    target = check_target(path, name)
    try:
        fd, tmp = tempfile.mkstemp(dir=str(target.parent), prefix=f".{target.name}.", suffix=f".tmp{target.suffix}")
    except OSError as exc:      # its message would name the temporary file, not the argument
        raise type(exc)(exc.errno, f"{name}: cannot create a file beside {str(target)!r} ({exc.strerror})") \
            from None
    tmp = Path(tmp)
    try:
        os.close(fd)
        yield tmp
        with open(tmp, "rb+") as f:    # what the writer wrote, on disk before the rename
            os.fsync(f.fileno())
        os.chmod(tmp, _mode_for(target))
        # the check again, just before the rename: a link put there meanwhile is not replaced either
        check_target(target, name)
        os.replace(tmp, target)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise
    _sync_folder(target.parent)


def _sync_folder(folder: Path) -> None:
    """Make the rename itself durable (where the platform lets a folder be opened)."""
    try:
        fd = os.open(str(folder), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_bytes(path, data: bytes, name: str = "path") -> Path:
    """Write data to path atomically (see :func:`replacing`); returns the Path."""
    with replacing(path, name) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return Path(path)


def write_text(path, text: str, name: str = "path", encoding: str = "utf-8") -> Path:
    """Write text to path atomically (see :func:`replacing`); returns the Path."""
    return write_bytes(path, text.encode(encoding), name)


def write_png(path, pixels, mode: str, name: str = "path") -> Path:
    """Write pixels ((H, W, C) uint8, PIL mode e.g. 'RGBA') as a PNG, atomically.

    path must end in .png: the file is a PNG whatever it is called, and a
    name that says otherwise is a mistake to report, not to follow."""
    from PIL import Image
    p = check_target(path, name)
    if p.suffix.lower() != ".png":
        raise ValidationError(f"{name}: expected a file name ending in .png, got {str(p)!r}")
    image = Image.fromarray(pixels, mode=mode)
    with replacing(p, name) as tmp:
        image.save(str(tmp), format="PNG")
    return p
