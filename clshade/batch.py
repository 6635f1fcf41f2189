"""Many frames: render a list of jobs on a local process pool or a Dask cluster.

``render_many(jobs)`` yields one result per job, in job order: the Frame, or
the Path written when the job names an output.  Each worker process keeps
one Renderer (its OpenCL context, built kernels and scratch buffers) and a
cache of the scene files it has read, reused by every job it runs: that reuse
is what a batch gains over separate ``clshade render`` calls.

Local pool: ``concurrent.futures.ProcessPoolExecutor``.  Forking the
caller, which may hold an OpenCL context (PoCL's thread pool) or numba's
threads, is unsafe; the workers fork instead from multiprocessing's fork
server, a fresh interpreter that imports clshade and loads the
rasterizer's compiled kernels once per calling process (clshade._batch_preload,
no OpenCL), so that a worker starts ready and a second batch starts in a
fraction of a second; where there is no fork server (Windows), spawn.  The
driver hands each worker the scene files it has read already.  The CPUs
are shared out: each of N workers gets CPUs // N rasterizer threads and PoCL
threads (workers that each spread over every core contend for them).

Frames come back through shared memory: the driver lends each job in flight
a block (a slot, reused from job to job), the worker writes the colour
there, and only the frame's small fields are pickled.  A worker that cannot
open the block (a Dask worker on another machine) pickles the colour.

Dask: with ``client`` (a ``dask.distributed.Client``) the jobs are
submitted to that cluster.  OpenCL contexts cannot be pickled, so no
Renderer travels: each worker process makes its own on its first job
(:func:`worker_renderer`, a per-process cache), with the CPUs of its host
shared out between the task threads on that host where the environment
does not set them.  A worker that dies has its tasks rescheduled by Dask
on the others; the frames do not change, since a frame depends only on its
job.

Memory stays bounded: at most ``window`` jobs (default twice the workers)
are in flight or waiting in the reorder buffer at once, and each result is
handed to the caller (or was written to disk by the worker) before more are
submitted.
"""
from __future__ import annotations

import dataclasses
import inspect
import os
import threading
import time
import traceback
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ValidationError
from .scene import Camera
from .settings import frame_settings

#: What a failed job's slot holds with on_error="yield", and what BatchError lists.
__all__ = ["Job", "JobError", "BatchError", "render_many", "run_job", "worker_renderer", "resolve"]


#: The Renderer.render arguments a Job's settings may hold (not gbuffer: a
#: job is rendered from its scene).
JOB_SETTINGS = frozenset(inspect.signature(frame_settings).parameters) | {"samples"}


@dataclass(frozen=True)
class Job:
    """One frame to render.

    scene: a clshade.Scene, a scenefile.SceneFile, or the path of a scene
    file (read by the worker, once per worker process, so that the job stays
    small to send).  width, height: pixels (None: the scene file's; needed
    for a bare Scene).  settings: keyword arguments of Renderer.render
    (shading, specular, precision, toon, specialize, tiled, rasterizer),
    over the scene file's [render] settings.  camera: a clshade.Camera that
    replaces the scene's (orbits).  edits: (parameter, value) pairs applied
    to the scene before rendering (clshade.animate.apply_edit: sweeps).
    output: a PNG path; the worker writes the frame there (Frame.save) and
    the job's result is that Path instead of the Frame."""
    scene: object
    width: int | None = None
    height: int | None = None
    settings: dict = field(default_factory=dict)
    camera: object = None
    edits: tuple = ()
    output: object = None

    def __post_init__(self):
        # checked where the job is made: in a worker the mistake would show only after its frame
        # (an output name the format cannot be told from), or as Python's own unpacking errors
        for name in ("width", "height"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValidationError(f"job.{name}: expected None or a whole number of pixels >= 1, got {value!r}")
        if not isinstance(self.settings, dict):
            raise ValidationError(f"job.settings: expected a dict of Renderer.render arguments, "
                                  f"got {type(self.settings).__name__}")
        unknown = sorted(set(self.settings) - JOB_SETTINGS, key=str)
        if unknown:
            raise ValidationError(f"job.settings: {', '.join(map(repr, unknown))}: expected Renderer.render "
                                  f"arguments ({', '.join(sorted(JOB_SETTINGS))})")
        if self.camera is not None and not isinstance(self.camera, Camera):
            raise ValidationError(f"job.camera: expected a clshade.Camera, got {type(self.camera).__name__}")
        edits = self.edits
        if isinstance(edits, (str, bytes)) or not isinstance(edits, Iterable) or not all(
                isinstance(e, (tuple, list)) and len(e) == 2 and isinstance(e[0], str) for e in edits):
            raise ValidationError(f"job.edits: expected (parameter, value) pairs such as "
                                  f"(('lights[0].position', (1, 2, 3)),), got {edits!r}")
        object.__setattr__(self, "edits", tuple(tuple(e) for e in edits))
        if self.output is not None:
            if not isinstance(self.output, (str, os.PathLike)):
                raise ValidationError(f"job.output: expected an image file path, got {type(self.output).__name__}")
            from .imageio_formats import format_of
            format_of(self.output, name="job.output")


class JobError(Exception):
    """A job that failed: index (its place in the batch), kind (the
    exception's type name), message, and the worker's traceback text."""

    def __init__(self, index: int, kind: str, message: str, details: str = ""):
        super().__init__(f"job {index}: {kind}: {message}")
        self.index, self.kind, self.message, self.details = index, kind, message, details

    def __reduce__(self):
        return (JobError, (self.index, self.kind, self.message, self.details))


class BatchError(Exception):
    """Raised after a batch in which jobs failed (every other job finished):
    failures is the list of JobError, by index."""

    def __init__(self, failures: list, total: int):
        self.failures, self.total = list(failures), total
        lines = "; ".join(str(f) for f in self.failures[:5])
        more = f"; and {len(self.failures) - 5} more" if len(self.failures) > 5 else ""
        super().__init__(f"{len(self.failures)} of {total} jobs failed: {lines}{more}")


# -- what runs in a worker ---------------------------------------------------------
_STATE_LOCK = threading.Lock()
_RENDERERS: dict = {}          # device -> Renderer, one per worker process
_SCENE_FILES: dict = {}        # (path, mtime_ns, size) -> SceneFile
_SCENE_FILES_MAX = 16
#: Times a job is submitted again after the local worker running it died
#: (Dask has its own setting: distributed.scheduler.allowed-failures).
_MAX_LOST = 3


def worker_renderer(device=None):
    """This process's Renderer for device (made on first use, then reused).

    Dask runs tasks on a worker's threads; a Renderer may be shared by
    threads (docs/design.md, section 5), so one per process suffices."""
    with _STATE_LOCK:
        renderer = _RENDERERS.get(device)
        if renderer is None:
            from .render import Renderer
            renderer = _RENDERERS[device] = Renderer(device)
        return renderer


def _scene_key(path):
    """(resolved path, mtime_ns, size) of a scene file, or None where it cannot be read."""
    p = Path(path).resolve()
    try:
        st = p.stat()
    except OSError:
        return None
    return (str(p), st.st_mtime_ns, st.st_size)


def _scene_file(path):
    """scenefile.load(path), cached per process while the file is unchanged."""
    from . import scenefile
    key = _scene_key(path)
    if key is None:
        return scenefile.load(path)      # its own error, naming the path
    with _STATE_LOCK:
        sf = _SCENE_FILES.get(key)
    if sf is None:
        sf = scenefile.load(key[0])
        _seed_scene_files({key: sf})
    return sf


def _seed_scene_files(files: dict):
    """Put {key: SceneFile} into this process's scene file cache."""
    with _STATE_LOCK:
        for key, sf in files.items():
            if key not in _SCENE_FILES and len(_SCENE_FILES) >= _SCENE_FILES_MAX:
                _SCENE_FILES.pop(next(iter(_SCENE_FILES)))
            _SCENE_FILES[key] = sf


def _read_scene_files(jobs) -> dict:
    """{key: SceneFile} of the jobs' scene file paths that this process has
    read already and that are unchanged since: the driver hands them to each
    local worker as it starts, which then neither reads nor parses them
    (the demo scene's bundled mesh alone cost a worker pyvista's import,
    0.4 s or more, before its first frame)."""
    keys = {_scene_key(j.scene) for j in jobs if isinstance(j.scene, (str, os.PathLike))}
    with _STATE_LOCK:
        return {k: _SCENE_FILES[k] for k in keys if k in _SCENE_FILES}


def resolve(job: Job) -> tuple:
    """(scene, width, height, render keyword arguments) of a job, with its
    camera and edits applied; ValidationError names what is wrong."""
    from . import scenefile
    from .scene import Scene
    if not isinstance(job, Job):
        raise ValidationError(f"job: expected a clshade.batch.Job, got {type(job).__name__}")
    source = job.scene
    if isinstance(source, (str, os.PathLike)):
        sf = _scene_file(source)
    elif isinstance(source, scenefile.SceneFile):
        sf = source
    elif isinstance(source, Scene):
        sf = None
    else:
        raise ValidationError(f"job.scene: expected a clshade.Scene, a SceneFile or a scene file path, "
                              f"got {type(source).__name__}")
    if sf is not None:
        scene, kwargs = sf.scene, sf.render_kwargs()
        width = sf.width if job.width is None else job.width
        height = sf.height if job.height is None else job.height
    else:
        scene, kwargs, width, height = source, {}, job.width, job.height
        if width is None or height is None:
            raise ValidationError("job.width, job.height: a job with a bare Scene needs both (pixels)")
    kwargs.update(job.settings)         # the job's fields were checked when it was made (Job.__post_init__)
    if job.camera is not None:
        scene = dataclasses.replace(scene, camera=job.camera)
    if job.edits:
        from .animate import apply_edit
        for parameter, value in job.edits:
            scene, kwargs = apply_edit(scene, kwargs, parameter, value,
                                       material_names=sf.material_names if sf is not None else ())
    return scene, width, height, kwargs


def run_job(job: Job, device=None, *, keep_gbuffer: bool = False, pixels: str = "frame"):
    """Render one job on this process's Renderer: the Frame (without its
    G-buffer unless keep_gbuffer: its lazily made planes are closures, which
    do not pickle, and are most of the bytes a worker would send back), or
    the Path written when job.output is set.  pixels="uint8": the Frame's
    colour is Frame.to_uint8() of it, (H, W, 4) uint8 for display."""
    scene, width, height, kwargs = resolve(job)
    frame = worker_renderer(device).render(scene, width, height, **kwargs)
    if job.output is not None:
        out = Path(job.output)
        out.parent.mkdir(parents=True, exist_ok=True)
        frame.save(out)
        return out
    if pixels == "uint8":
        return dataclasses.replace(frame, color=frame.to_uint8(), gbuffer=None)
    return frame if keep_gbuffer else dataclasses.replace(frame, gbuffer=None)


@dataclass(frozen=True)
class _Slot:
    """A shared memory block the driver lends a job for its frame's colour:
    the block's name, its usable bytes (after the header) and the random
    nonce of this loan, written in the block's header, by which a worker
    knows that the block it opened by that name is this driver's, lent to
    this job (a Dask worker on another machine, or in another IPC
    namespace, finds no such block, or one with other bytes)."""
    name: str
    nbytes: int
    nonce: bytes


@dataclass(frozen=True)
class _SharedColor:
    """What a worker returns in place of a frame's colour written into its
    job's slot: the array's shape and dtype (numpy's str)."""
    shape: tuple
    dtype: str


#: Bytes before a slot's pixels: the nonce, padded so that the pixels stay 64-byte aligned.
_HEADER = 64
_NONCE = 16


def _open_block(name: str, size: int):
    """(a writable buffer of the first size bytes of the existing shared
    memory block name, the function that closes it) for a worker to write
    into, or None where there is no such block of that size.

    Not multiprocessing.shared_memory.SharedMemory on POSIX: before Python
    3.13, opening a block with it registers the block with the worker's
    resource tracker, which then unlinks it, or warns of a leak, when that
    tracker ends, although the block is the driver's (a Dask worker's
    tracker is its nanny's).  MAP_POPULATE maps every page in one call:
    the pages are resident already (the driver made them), and faulting
    them in one by one cost more than the copy."""
    import mmap
    if os.name == "nt":                # no resource tracker on Windows
        from multiprocessing import shared_memory
        try:
            block = shared_memory.SharedMemory(name=name)
        except OSError:
            return None
        if block.size < size:
            block.close()
            return None
        return block.buf, block.close
    try:
        import _posixshmem
    except ImportError:                # pragma: no cover - a POSIX Python without shm_open
        return None
    try:
        fd = _posixshmem.shm_open("/" + name, os.O_RDWR, mode=0o600)
    except OSError:
        return None
    try:
        if os.fstat(fd).st_size < size:
            return None
        mapped = mmap.mmap(fd, size, flags=mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0))
    finally:
        os.close(fd)
    return mapped, mapped.close


def _write_slot(frame, slot: _Slot):
    """frame with its colour written into slot (and replaced by a
    _SharedColor), or the frame as it is where the slot cannot take it
    (too small, not found, not this driver's): its colour then travels
    pickled, and the driver makes its slots big enough from then on."""
    import numpy as np
    color = frame.color
    if color.nbytes > slot.nbytes or not color.flags.c_contiguous:
        return frame
    opened = _open_block(slot.name, _HEADER + color.nbytes)
    if opened is None:
        return frame
    buffer, close = opened
    try:
        with memoryview(buffer) as buf:
            if bytes(buf[:_NONCE]) != slot.nonce:
                return frame
            pixels = np.frombuffer(buf, np.uint8, color.nbytes, _HEADER)
            pixels[...] = color.reshape(-1).view(np.uint8)
            del pixels                 # its export of buf ends before buf is released
    finally:
        close()
    return dataclasses.replace(frame, color=_SharedColor(color.shape, color.dtype.str))


class _Slots:
    """The driver's shared memory blocks, one per job in flight, reused
    from job to job (a block made for each frame cost its pages' faults on
    both sides, about 3 ms a 640x480 frame).  nbytes: a slot's size,
    learnt from the first frame that came back pickled (None before: the
    first jobs get no slot)."""

    def __init__(self):
        self.nbytes = None
        self.free: list = []
        self.blocks: dict = {}       # name -> (SharedMemory, _Slot)
        self.failed = False

    def take(self):
        """A free slot, a new one, or None (size not known yet, or no block can be made)."""
        if self.nbytes is None or self.failed:
            return None
        block = None
        while self.free and block is None:
            slot = self.free.pop()
            if slot.nbytes >= self.nbytes:
                block = self.blocks[slot.name][0]
            else:
                self._drop(slot)
        if block is None:
            from multiprocessing import shared_memory
            try:
                block = shared_memory.SharedMemory(create=True, size=_HEADER + self.nbytes)
            except OSError:
                self.failed = True
                return None
        # a new nonce for each loan: a worker still writing for an earlier
        # loan of the block (one Dask gave up for lost) finds it changed
        slot = _Slot(block.name, self.nbytes, os.urandom(_NONCE))
        block.buf[:_NONCE] = slot.nonce
        self.blocks[slot.name] = (block, slot)
        return slot

    def give_back(self, slot):
        if slot is not None:
            self.free.append(slot)

    def learn(self, nbytes: int):
        """A frame of nbytes came back without a slot that fits: slots are that big from now on."""
        if self.nbytes is None or nbytes > self.nbytes:
            self.nbytes = nbytes

    def read(self, result, slot):
        """result with its colour copied out of slot (when the worker wrote it there)."""
        import numpy as np
        ref = getattr(result, "color", None)
        if isinstance(ref, _SharedColor):
            dtype = np.dtype(ref.dtype)
            count = int(np.prod(ref.shape, dtype=np.int64))
            block = self.blocks[slot.name][0]
            color = np.frombuffer(block.buf, dtype, count, _HEADER).reshape(ref.shape).copy()
            return dataclasses.replace(result, color=color)
        if isinstance(getattr(result, "color", None), np.ndarray):
            self.learn(result.color.nbytes)
        return result

    def _drop(self, slot):
        block, _ = self.blocks.pop(slot.name)
        block.close()
        block.unlink()

    def close(self):
        """Free every block (no job may still write into one)."""
        for name in list(self.blocks):
            self._drop(self.blocks[name][1])
        self.free.clear()


def _task(index: int, job: Job, device, keep_gbuffer, slot: _Slot | None = None, share=None):
    """A worker's unit of work: (index, result) or (index, JobError); a job's
    own error never fails the task, so that the other jobs go on.
    keep_gbuffer: True, False, or "uint8" (render_many's pixels="uint8").
    slot: where to leave a frame's colour (_write_slot), instead of
    pickling it.  share: a Dask worker's CPU share (_dask_share)."""
    try:
        _dask_share(share)
        if keep_gbuffer == "uint8":
            result = run_job(job, device, pixels="uint8")
        else:
            result = run_job(job, device, keep_gbuffer=keep_gbuffer)
        if slot is not None and not isinstance(result, Path):
            result = _write_slot(result, slot)
        return index, result
    except Exception as exc:
        return index, JobError(index, type(exc).__name__, str(exc).strip(), traceback.format_exc())


def _cpus() -> int:
    """The CPUs this process may run on (its affinity where the OS has one:
    a container's or taskset's share, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:              # not on Linux
        return os.cpu_count() or 1


def _cap_threads(raster: int | None, opencl: int | None, force: bool):
    """Set this process's rasterizer threads (CLSHADE_RASTER_THREADS) and
    PoCL's CPU device threads (POCL_MAX_PTHREAD_COUNT, read when the OpenCL
    platform starts, hence before the first Renderer).  Workers that each
    spread over every core contend for them: on 2 cores, 2 workers with 2
    threads each rendered 30-50 % fewer frames per second than with 1.
    force: override what the environment already says (an explicit
    threads=); otherwise only fill in what it leaves unset.  Neither count
    changes a frame's pixels."""
    for name, value in (("CLSHADE_RASTER_THREADS", raster), ("POCL_MAX_PTHREAD_COUNT", opencl)):
        if value is not None and (force or not os.environ.get(name, "").strip()):
            os.environ[name] = str(value)


def _pool_context():
    """The local pool's start method: the fork server where there is one
    (POSIX), preloading clshade._batch_preload, else spawn.

    Forking the caller itself is unsafe (its OpenCL context, PoCL's and
    numba's threads), and spawn makes every worker of every batch import
    numpy, pyopencl and numba and load the rasterizer's kernels again: on 2
    cores, 0.7 s of CPU per worker before its first frame, which 2 workers
    starting together spend twice.  The fork server is one fresh interpreter
    per calling process that does that once; its workers fork from it
    ready.  It is multiprocessing's own, shared with the caller's other
    users of it: the preload is added to the list it already has, and
    applies only if the server has not started yet."""
    import multiprocessing
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    try:
        from multiprocessing import forkserver
        preload = list(getattr(forkserver._forkserver, "_preload_modules", ["__main__"]))
    except Exception:                  # pragma: no cover - another multiprocessing
        preload = ["__main__"]
    if "clshade._batch_preload" not in preload:
        context.set_forkserver_preload(preload + ["clshade._batch_preload"])
    return context


def _warm_up(device, threads, force=True, scene_files=None, env=None):
    """Local pool initializer: take the caller's environment (env; None:
    the worker has it already), cap the worker's threads (None: leave the
    defaults; see _cap_threads), take the scene files the driver has read,
    make the worker's Renderer before its first job, and have the worker
    end without the interpreter's teardown (_exit_quickly)."""
    import atexit
    atexit.register(_exit_quickly)
    if env is not None:
        os.environ.clear()
        os.environ.update(env)
    _cap_threads(threads, threads, force)
    if scene_files:
        _seed_scene_files(scene_files)
    worker_renderer(device)


def _exit_quickly():
    """A local worker's last exit handler: flush its output and end the
    process there, as multiprocessing's fork start method ends its children,
    instead of the spawn method's full interpreter teardown (every module,
    the OpenCL context, numba and, where a scene needed it, VTK: 0.6 to 1 s
    of CPU per worker here, which the next batch or the caller's own work
    would compete with).  Registered first in the worker, it runs after
    the handlers registered later (atexit runs them last in, first out)."""
    import sys
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:
            pass
    os._exit(0)


def _dask_share(share):
    """On a Dask worker, before its first Renderer: share out the host's
    CPUs.  share: {worker address: (task threads, worker processes) on
    that worker's host}, from the scheduler.  Each task's rasterizer gets
    the CPUs // the task threads on the host, each process's PoCL device
    the CPUs // the processes; where the environment sets them already, or
    this process has made its Renderer (OpenCL has started), nothing
    changes."""
    if not share:
        return
    with _STATE_LOCK:
        if _RENDERERS:
            return
    try:
        from distributed import get_worker
        tasks, processes = share[get_worker().address]
    except (ImportError, ValueError, KeyError):      # not on a worker, or one that joined later
        return
    cpus = _cpus()
    if processes > 1 or tasks > 1:
        _cap_threads(max(1, cpus // tasks), max(1, cpus // processes), force=False)


# -- the driver ------------------------------------------------------------------------
class _Bar:
    """The rich progress bar: frames done of total, frames per second, time left."""

    def __init__(self, total: int, enabled: bool, label: str = "frames"):
        self.progress = None
        if not enabled:
            return
        from rich.console import Console
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn,
                                   TimeElapsedColumn, TimeRemainingColumn)
        from rich.text import Text

        class FramesPerSecond(ProgressColumn):
            def render(self, task):
                elapsed = task.elapsed or 0.0
                rate = task.completed / elapsed if elapsed > 0 and task.completed else None
                return Text(f"{rate:6.2f} fps" if rate else "   --- fps")

        self.progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                 FramesPerSecond(), TimeElapsedColumn(), TextColumn("left"),
                                 TimeRemainingColumn(), console=Console(stderr=True))
        self.progress.start()
        self.task = self.progress.add_task(label, total=total)

    def advance(self):
        if self.progress is not None:
            self.progress.advance(self.task)

    def close(self):
        if self.progress is not None:
            self.progress.stop()


def _check_jobs(jobs) -> list:
    if isinstance(jobs, (Job, str, os.PathLike)) or not isinstance(jobs, Iterable):
        raise ValidationError(f"jobs: expected a sequence of clshade.batch.Job, got {type(jobs).__name__}")
    jobs = list(jobs)
    for i, job in enumerate(jobs):
        if not isinstance(job, Job):
            raise ValidationError(f"jobs[{i}]: expected a clshade.batch.Job, got {type(job).__name__}")
    return jobs


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValidationError(f"{name}: expected a whole number >= 1, got {value!r}")
    return value


class _LocalPool:
    """concurrent.futures' ProcessPoolExecutor (spawn), one Renderer per worker.

    A worker process that dies breaks the whole executor (every job in
    flight fails with BrokenProcessPool); the driver then starts a new one
    and submits those jobs again (restart), as Dask reschedules the tasks
    of a lost worker."""

    def __init__(self, workers: int, device, threads, force: bool = True, scene_files=None):
        from concurrent.futures.process import BrokenProcessPool
        self.workers, self.device, self.threads, self.lost = workers, device, threads, BrokenProcessPool
        self.force, self.scene_files = force, scene_files
        self.restarts = 0
        self._start()

    def _start(self):
        from concurrent.futures import ProcessPoolExecutor
        context = _pool_context()
        # a forked worker has the fork server's environment: it takes the caller's as it is now
        env = dict(os.environ) if context.get_start_method() == "forkserver" else None
        self.executor = ProcessPoolExecutor(max_workers=self.workers, mp_context=context, initializer=_warm_up,
                                            initargs=(self.device, self.threads, self.force, self.scene_files,
                                                      env))

    def submit(self, *args):
        try:
            return self.executor.submit(_task, *args)
        except self.lost:
            self.restart(self.executor)
            return self.executor.submit(_task, *args)

    def restart(self, broken):
        """A new executor in place of broken (once per broken executor)."""
        if broken is self.executor:
            self.executor.shutdown(wait=False, cancel_futures=True)
            self.restarts += 1
            self._start()

    @staticmethod
    def wait(futures):
        from concurrent.futures import FIRST_COMPLETED, wait
        return wait(futures, return_when=FIRST_COMPLETED).done

    @staticmethod
    def result(future):
        return future.result()

    def close(self, wait: bool = True):
        self.executor.shutdown(wait=wait, cancel_futures=True)


class _DaskPool:
    """A dask.distributed Client's cluster; each worker process makes its Renderer on its first job.

    Finished tasks are collected by distributed.as_completed with their
    results, fetched on the client's event loop as each task ends, instead
    of a wait over every future in flight and then a gather per result
    (two round trips through the client's loop per frame)."""

    def __init__(self, client):
        from distributed import as_completed
        self.client = client
        self.lost = ()          # Dask itself reschedules the tasks of a lost worker
        self.executor = client
        self.share = _dask_hosts(client)
        self.finished = as_completed(loop=client.loop, with_results=True, raise_errors=False)
        self.results: dict = {}

    def submit(self, *args):
        # pure=False: two equal jobs are two frames, not one cached task
        future = self.client.submit(_task, *args, self.share, pure=False)
        self.finished.add(future)
        return future

    def wait(self, futures):
        for future, result in self.finished.next_batch(block=True):
            self.results[future] = result
        return [f for f in futures if f in self.results]

    def result(self, future):
        result = self.results.pop(future)
        if future.status == "error":     # result is (type, exception, traceback)
            raise result[1].with_traceback(result[2])
        return result

    def close(self, wait: bool = True):
        self.results.clear()      # cancelled tasks still pass through finished, and are dropped with it


def _dask_hosts(client) -> dict:
    """{worker address: (task threads, worker processes) on its host} of the cluster now."""
    try:
        workers = client.scheduler_info()["workers"]
    except Exception:   # pragma: no cover - an unusual client: leave the workers' settings
        return {}
    hosts: dict = {}
    for info in workers.values():
        tasks, processes = hosts.get(info.get("host"), (0, 0))
        hosts[info.get("host")] = (tasks + int(info.get("nthreads", 1)), processes + 1)
    return {address: hosts[info.get("host")] for address, info in workers.items()}


def _outcome(index: int, result, slots: _Slots, slot):
    """(index, result or JobError) of a finished future, whatever went wrong
    in getting it (a worker lost too often, the pool broken), with the
    frame's colour read out of its slot.  result: a function giving the
    future's result."""
    try:
        got_index, result = result()
        return got_index, slots.read(result, slot)
    except Exception as exc:
        return index, JobError(index, type(exc).__name__, str(exc).strip(), traceback.format_exc())


def render_many(jobs, *, client=None, workers: int | None = None, progress: bool = True, device=None,
                window: int | None = None, on_error: str = "raise", keep_gbuffer: bool = False,
                threads: int | None = None, pixels: str = "frame") -> Iterator:
    """Render jobs, yielding one result per job in job order.

    jobs: a sequence of Job.  client: None (a local process pool of workers
    processes, default os.cpu_count()) or a dask.distributed.Client (then
    workers is the cluster's).  progress: draw a rich progress bar on
    stderr (frames done, frames per second, time left).  device: the
    OpenCL device name every worker's Renderer uses (None: the default).
    window: jobs in flight or waiting to be yielded at once (default twice
    the workers): memory stays bounded by it.  keep_gbuffer: frames keep
    their G-buffer (many more bytes per frame; a G-buffer whose planes are
    still to be made holds closures, which cannot be sent between
    processes: such a job fails).  threads: threads of each local worker's
    rasterizer and OpenCL CPU device (default: the CPUs this process may
    use shared out between the workers, at least 1, where the environment
    does not set CLSHADE_RASTER_THREADS or POCL_MAX_PTHREAD_COUNT; a single
    worker keeps the defaults, every core).  On Dask, each worker process
    shares out its host's CPUs between the task threads there, again unless
    its environment sets them.

    pixels: "frame" (default) or "uint8": each result is then the (H, W, 4)
    uint8 array Frame.to_uint8() gives (sRGB, for display and video), made
    by the workers, so that the encoding, 30-40 ms a 640x480 frame here, is
    spread over them instead of done by the caller, and a quarter of the
    bytes come back.

    Results: a Frame (colour (H, W, 4) float32, gbuffer None unless
    keep_gbuffer) or, for jobs with an output, the Path written.  Frames
    are bitwise equal to the same jobs rendered one by one on one Renderer.
    on_error: "raise" (default): a failed job is skipped in the output and,
    once every other job has finished, BatchError lists each failure with
    its index; "yield": a failed job's slot holds its JobError.

    Nothing runs until the result is iterated; list(render_many(...))
    holds every frame at once."""
    jobs = _check_jobs(jobs)
    if on_error not in ("raise", "yield"):
        raise ValidationError(f"on_error: expected 'raise' or 'yield', got {on_error!r}")
    if client is not None and workers is not None:
        raise ValidationError("workers: give workers (a local pool) or client (a Dask cluster), not both")
    if workers is not None:
        _positive_int("workers", workers)
    if window is not None:
        _positive_int("window", window)
    if threads is not None:
        _positive_int("threads", threads)
        if client is not None:
            raise ValidationError("threads: applies to the local pool; set a Dask worker's threads where it starts")
    if pixels not in ("frame", "uint8"):
        raise ValidationError(f"pixels: expected 'frame' or 'uint8', got {pixels!r}")
    if pixels == "uint8" and keep_gbuffer:
        raise ValidationError("keep_gbuffer: a uint8 result has no G-buffer; give pixels='frame' to keep it")
    if client is not None and not hasattr(client, "submit"):
        raise ValidationError(f"client: expected a dask.distributed.Client, got {type(client).__name__}")
    return _run(jobs, client, workers, progress, device, window, on_error,
                "uint8" if pixels == "uint8" else keep_gbuffer, threads)


def _dask_workers(client) -> int:
    try:
        return max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values()))
    except Exception:   # pragma: no cover - an unusual client: one at a time is still correct
        return 1


def _run(jobs, client, workers, progress, device, window, on_error, keep_gbuffer, threads):
    total = len(jobs)
    if total == 0:
        return
    if client is None:
        n = min(workers or _cpus(), total)
        force = threads is not None
        if threads is None and n > 1:
            threads = max(1, _cpus() // n)
        pool = _LocalPool(n, device, threads, force, _read_scene_files(jobs))
    else:
        n = _dask_workers(client)
        pool = _DaskPool(client)
    window = window or 2 * n
    bar = _Bar(total, progress)
    slots = _Slots()
    failures = []
    in_flight: dict = {}         # future -> (index, the executor it went to, its slot)
    done: dict = {}              # index -> result, the reorder buffer
    lost = [0] * total           # times each job's worker died under it
    next_submit = next_yield = 0
    finished = False

    def submit(index, slot):
        future = pool.submit(index, jobs[index], device, keep_gbuffer, slot)
        in_flight[future] = (index, pool.executor, slot)

    try:
        while next_yield < total:
            # keep the window full: jobs in flight plus results waiting for their turn
            while next_submit < total and len(in_flight) + len(done) < window:
                submit(next_submit, slots.take())
                next_submit += 1
            if next_yield not in done:
                for future in pool.wait(list(in_flight)):
                    index, executor, slot = in_flight.pop(future)
                    if pool.lost and isinstance(future.exception(), pool.lost) and lost[index] < _MAX_LOST:
                        lost[index] += 1
                        pool.restart(executor)
                        submit(index, slot)
                        continue
                    done[index] = _outcome(index, lambda: pool.result(future), slots, slot)[1]
                    slots.give_back(slot)
                    bar.advance()
                continue
            result = done.pop(next_yield)
            next_yield += 1
            if isinstance(result, JobError):
                failures.append(result)
                if on_error == "raise":
                    continue
            elif keep_gbuffer == "uint8" and not isinstance(result, Path):
                result = result.color           # pixels="uint8": the display array itself
            yield result
        finished = True
    finally:
        for future in in_flight:
            future.cancel()
        # Every frame taken: nothing is left to wait for, and the workers'
        # exit (interpreter and OpenCL teardown, 0.3 to 0.9 s here) goes on
        # while the caller carries on.  Stopped early: the local pool waits
        # for the jobs it could not cancel, which may still write into slots.
        pool.close(wait=not finished)
        slots.close()
        bar.close()
    if failures and on_error == "raise":
        raise BatchError(failures, total)


def timed(jobs, **kwargs) -> tuple[list, float]:
    """(results, seconds): render_many(jobs, **kwargs) run to the end (bench)."""
    t0 = time.perf_counter()
    results = list(render_many(jobs, **kwargs))
    return results, time.perf_counter() - t0
