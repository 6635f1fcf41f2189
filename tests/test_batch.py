"""clshade.batch on the local process pool: job order, frames bitwise equal
to serial rendering, failed jobs reported by index, outputs written, the
window that bounds memory, and bad input."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import clshade
from clshade import animate, batch
from clshade.errors import ValidationError

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "scenes" / "demo.toml"
SIZE = (96, 72)


def serial(renderer, jobs):
    """The frames of jobs rendered one by one in this process."""
    out = []
    for job in jobs:
        scene, w, h, kwargs = batch.resolve(job)
        out.append(renderer.render(scene, w, h, **kwargs).color)
    return out


@pytest.fixture(scope="module")
def pool_run(tmp_path_factory):
    """One pooled batch (2 workers) of orbit frames, sweep frames, a bad job
    and written outputs, run once for the module's tests."""
    out = tmp_path_factory.mktemp("batch")
    orbit = animate.orbit(str(DEMO), 4, width=SIZE[0], height=SIZE[1])
    sweep = animate.sweep(str(DEMO), "render.shading", ["flat", "gouraud", "toon"], width=SIZE[0], height=SIZE[1])
    bad = batch.Job(str(DEMO), *SIZE, settings={"precision": "quad"})
    written = animate.orbit(str(DEMO), 2, width=SIZE[0], height=SIZE[1], output=out / "f_{:02d}.png")
    jobs = orbit + sweep + [bad] + written
    results = list(batch.render_many(jobs, workers=2, progress=False, on_error="yield", window=3))
    return jobs, results, out


def test_results_in_job_order_bitwise_equal_to_serial(pool_run, renderer):
    jobs, results, _ = pool_run
    frames = [(j, r) for j, r in zip(jobs, results) if j.output is None and not isinstance(r, batch.JobError)]
    assert len(frames) == 7
    expected = serial(renderer, [j for j, _ in frames])
    for (job, got), want in zip(frames, expected):
        assert isinstance(got, clshade.Frame)
        assert got.gbuffer is None                # not sent back unless keep_gbuffer
        assert got.color.dtype == np.float32 and got.color.shape == (SIZE[1], SIZE[0], 4)
        assert np.array_equal(got.color, want)
    # the sweep's frames come back in the order of its values
    assert [r.shading for r in results[4:7]] == ["flat", "gouraud", "toon"]
    # and the orbit's frames differ from each other (the camera moved)
    assert not np.array_equal(results[0].color, results[1].color)


def test_failed_job_reported_with_its_index_and_others_finish(pool_run):
    jobs, results, _ = pool_run
    assert len(results) == len(jobs)
    err = results[7]
    assert isinstance(err, batch.JobError)
    assert err.index == 7 and err.kind == "ValidationError"
    assert "precision" in err.message and "quad" in err.message
    assert str(err).startswith("job 7: ValidationError:")
    assert all(not isinstance(r, batch.JobError) for i, r in enumerate(results) if i != 7)


def test_outputs_are_written_by_the_workers(pool_run, renderer):
    jobs, results, out = pool_run
    from PIL import Image
    assert results[8:] == [out / "f_00.png", out / "f_01.png"]
    want = serial(renderer, jobs[8:9])[0]
    got = np.asarray(Image.open(results[8]))
    # what the serial frame's PNG holds (sRGB-encoded by default, as Frame.save writes it)
    from clshade.imageio_formats import display, quantize
    assert np.array_equal(got, quantize(display(want, None, 0.0)))


def test_on_error_raise_lists_failures_after_the_rest(tmp_path):
    jobs = [batch.Job(str(DEMO), 32, 24), batch.Job(str(DEMO), 32, 24, settings={"shading": "glossy"}),
            batch.Job(str(DEMO), 32, 24)]
    got = []
    with pytest.raises(batch.BatchError) as info:
        for r in batch.render_many(jobs, workers=1, progress=False):
            got.append(r)
    assert len(got) == 2 and all(isinstance(r, clshade.Frame) for r in got)
    assert [f.index for f in info.value.failures] == [1]
    assert "1 of 3 jobs failed" in str(info.value) and "shading" in str(info.value)


def test_window_bounds_jobs_in_flight(monkeypatch):
    """At most window jobs are submitted and not yet handed to the caller."""
    from concurrent.futures import Future

    class FakePool:
        lost = ()
        executor = None

        def __init__(self, *a):
            self.pending = []
            self.outstanding = 0
            self.peak = 0

        def submit(self, index, job, device, keep, slot):
            f = Future()
            f.set_result((index, index))
            self.outstanding += 1
            self.peak = max(self.peak, self.outstanding)
            return f

        @staticmethod
        def wait(futures):
            return set(list(futures)[:1])

        @staticmethod
        def result(future):
            return future.result()

        def close(self, wait=True):
            pass

    made = []
    monkeypatch.setattr(batch, "_LocalPool", lambda *a: made.append(FakePool()) or made[-1])
    jobs = [batch.Job(str(DEMO))] * 20
    it = batch.render_many(jobs, workers=2, window=3, progress=False)
    seen = []
    for r in it:
        seen.append(r)
        made[0].outstanding -= 1
        assert made[0].peak <= 3
    assert seen == list(range(20))


@pytest.mark.parametrize("kwargs, match", [
    ({"workers": 0}, "workers: expected a whole number >= 1"),
    ({"workers": 2.5}, "workers: expected a whole number"),
    ({"window": 0}, "window: expected"),
    ({"threads": 0}, "threads: expected a whole number"),
    ({"on_error": "ignore"}, "on_error: expected 'raise' or 'yield'"),
    ({"client": object()}, "client: expected a dask.distributed.Client"),
])
def test_bad_arguments_named(kwargs, match):
    with pytest.raises(ValidationError, match=match):
        batch.render_many([batch.Job(str(DEMO))], **kwargs)


def test_bad_jobs_named():
    with pytest.raises(ValidationError, match=r"jobs\[1\]: expected a clshade.batch.Job"):
        batch.render_many([batch.Job(str(DEMO)), "scene.toml"])
    with pytest.raises(ValidationError, match="jobs: expected a sequence"):
        batch.render_many(batch.Job(str(DEMO)))
    with pytest.raises(ValidationError, match="job.width, job.height"):
        batch.resolve(batch.Job(clshade.scenefile.load(DEMO).scene))
    with pytest.raises(ValidationError, match="job.scene: expected"):
        batch.resolve(batch.Job(42))
    with pytest.raises(ValidationError, match="job.camera"):
        batch.Job(str(DEMO), camera="front")


@pytest.mark.parametrize("fields, match", [
    ({"edits": ("x",)}, r"job.edits: expected \(parameter, value\) pairs"),
    ({"edits": "lights[0].position"}, r"job.edits: expected \(parameter, value\) pairs"),
    ({"output": 5}, "job.output: expected an image file path, got int"),
    ({"output": "frame.gif"}, "job.output: unknown image format '.gif'"),     # told now, not after its frame
    ({"settings": {"foo": 1}}, "job.settings: 'foo': expected Renderer.render arguments"),
    ({"settings": {"gbuffer": None}}, "job.settings: 'gbuffer'"),
    ({"settings": [("shading", "flat")]}, "job.settings: expected a dict"),
    ({"width": 0}, "job.width: expected None or a whole number of pixels"),
    ({"height": True}, "job.height: expected None or a whole number of pixels"),
])
def test_a_job_is_checked_when_it_is_made(fields, match):
    with pytest.raises(ValidationError, match=match):
        batch.Job(str(DEMO), **fields)


def test_a_job_edits_list_becomes_pairs_it_can_apply():
    job = batch.Job(str(DEMO), 32, 24, edits=[["lights[0].position", (1, 2, 3)]])
    assert job.edits == (("lights[0].position", (1, 2, 3)),)
    assert batch.resolve(job)[0].lights[0].position[:3] == (1.0, 2.0, 3.0)


def test_no_jobs_no_pool():
    assert list(batch.render_many([], progress=False)) == []


def test_worker_renderer_is_made_once_per_process():
    a = batch.worker_renderer()
    assert batch.worker_renderer() is a


def test_scene_file_cache_follows_changes(tmp_path):
    path = tmp_path / "s.toml"
    text = DEMO.read_text().replace('shading = "phong"', 'shading = "flat"')
    path.write_text(text)
    first = batch.resolve(batch.Job(str(path)))
    assert first[3]["shading"] == "flat"
    assert batch.resolve(batch.Job(str(path)))[0] is first[0]          # read once
    path.write_text(text.replace('shading = "flat"', 'shading = "toon"') + "\n")
    assert batch.resolve(batch.Job(str(path)))[3]["shading"] == "toon"  # changed: read again


def _die_once(marker: str, path: str) -> str:
    """Unpickled in a worker: the first time, kill that worker process
    outright (as an out-of-memory kill would); afterwards, the scene path."""
    if not os.path.exists(marker):
        Path(marker).write_text("died")
        os._exit(1)
    return path


class _DeadlyPath:
    def __init__(self, marker, path):
        self.marker, self.path = marker, path

    def __reduce__(self):
        return _die_once, (self.marker, self.path)


def test_a_dead_local_worker_is_replaced_and_its_jobs_run_again(tmp_path, renderer):
    marker = str(tmp_path / "died")
    jobs = animate.orbit(str(DEMO), 4, width=48, height=36)
    jobs[1] = batch.Job(_DeadlyPath(marker, str(DEMO)), 48, 36, camera=jobs[1].camera)
    results = list(batch.render_many(jobs, workers=2, progress=False))
    assert os.path.exists(marker)                     # a worker did die under job 1
    assert len(results) == 4
    for got, want in zip(results, serial(renderer, [batch.Job(str(DEMO), 48, 36, camera=j.camera) for j in jobs])):
        assert np.array_equal(got.color, want)


@pytest.mark.skipif(not os.path.isdir("/dev/shm"), reason="shared memory blocks are listed in /dev/shm on Linux only")
def test_shared_memory_freed_also_when_the_caller_stops_early():
    before = {n for n in os.listdir("/dev/shm") if n.startswith("psm_")}
    jobs = animate.orbit(str(DEMO), 6, width=64, height=48)
    it = batch.render_many(jobs, workers=2, window=4, progress=False)
    first = next(it)
    assert first.color.shape == (48, 64, 4)
    it.close()                                   # three or so frames were done or in flight
    after = {n for n in os.listdir("/dev/shm") if n.startswith("psm_")}
    assert after - before == set()


def test_samples_sweep_renders_each_count_as_serial(renderer):
    """sweep(scene, 'render.samples', [1, 4, 9]): one frame per count, each
    bitwise equal to Renderer.render(..., samples=N) of the same scene; more
    samples change only pixels (the frame keeps its size)."""
    jobs = animate.sweep(str(DEMO), "render.samples", [1, 4, 9], width=SIZE[0], height=SIZE[1])
    results = list(batch.render_many(jobs, workers=2, progress=False))
    scene = clshade.scenefile.load(DEMO)
    kwargs = {k: v for k, v in scene.render_kwargs().items() if k != "samples"}
    frames = {n: renderer.render(scene.scene, *SIZE, samples=n, **kwargs).color for n in (1, 4, 9)}
    for got, n in zip(results, (1, 4, 9)):
        assert got.color.shape == (SIZE[1], SIZE[0], 4)
        assert np.array_equal(got.color, frames[n]), f"samples={n}"
    # the counts did reach the renderer: antialiased edges differ from the one-sample frame
    assert not np.array_equal(frames[4], frames[1]) and not np.array_equal(frames[9], frames[4])


def test_a_frame_travels_through_its_slot_and_only_into_its_own():
    """_task writes a frame's colour into the shared memory slot it was lent
    (the driver reads the same bytes back); a slot with another nonce, one
    too small, or one that is gone leaves the colour in the frame instead."""
    import dataclasses
    job = animate.orbit(str(DEMO), 3, width=40, height=30)[1]
    slots = batch._Slots()
    try:
        assert slots.take() is None                    # size not known before the first frame
        _, plain = batch._task(0, job, None, False)
        assert isinstance(plain.color, np.ndarray)
        slots.read(plain, None)                        # learns the size from it
        slot = slots.take()
        assert slot is not None and slot.nbytes == plain.color.nbytes
        _, sent = batch._task(0, job, None, False, slot)
        assert isinstance(sent.color, batch._SharedColor)
        got = slots.read(sent, slot)
        assert got.color.dtype == plain.color.dtype and np.array_equal(got.color, plain.color)
        # the copy is the caller's: the slot's next frame does not change it
        slots.give_back(slot)
        again = slots.take()
        assert again.name == slot.name and again.nonce != slot.nonce    # the same block, a new loan
        other = batch._task(0, animate.orbit(str(DEMO), 3, width=40, height=30)[2], None, False, again)[1]
        assert np.array_equal(got.color, plain.color) and isinstance(other.color, batch._SharedColor)
        # a stale loan (old nonce), a block too small, a block that is gone: the colour stays in the frame
        for bad in (slot, dataclasses.replace(again, nbytes=again.nbytes - 1),
                    dataclasses.replace(again, name=again.name + "x")):
            _, back = batch._task(0, job, None, False, bad)
            assert isinstance(back.color, np.ndarray) and np.array_equal(back.color, plain.color)
    finally:
        slots.close()
    assert slots.blocks == {}


@pytest.mark.skipif(not os.path.isdir("/dev/shm"), reason="shared memory blocks are listed in /dev/shm on Linux only")
def test_slots_are_reused_and_freed_after_a_batch():
    """A batch makes about one slot per job in flight (window), not one per frame, and frees them all."""
    before = {n for n in os.listdir("/dev/shm") if n.startswith("psm_")}
    made = []
    real = batch._Slots.take

    def take(self):
        slot = real(self)
        if slot is not None and slot.name not in made:
            made.append(slot.name)
        return slot

    jobs = animate.orbit(str(DEMO), 12, width=64, height=48)
    import unittest.mock
    with unittest.mock.patch.object(batch._Slots, "take", take):
        results = list(batch.render_many(jobs, workers=2, window=3, progress=False))
    assert len(results) == 12 and 1 <= len(made) <= 3
    after = {n for n in os.listdir("/dev/shm") if n.startswith("psm_")}
    assert after - before == set()


def _compiled_kernels_ready():
    """Run in a pool worker: the compiled rasterizer's kernels this process has before any frame."""
    from clshade import raster
    return sorted(k for k, v in raster._COMPILED.items() if v is not None)


def _environment(name):
    """Run in a pool worker: its environment's value of name."""
    return os.environ.get(name)


@pytest.mark.skipif("forkserver" not in __import__("multiprocessing").get_all_start_methods(),
                    reason="no fork server on this platform (spawn is used)")
def test_local_workers_fork_from_a_server_that_has_the_kernels_ready():
    """The local pool's workers come from the fork server, whose preload has
    loaded the rasterizer's kernels: a worker has them before its first frame."""
    from concurrent.futures import ProcessPoolExecutor
    context = batch._pool_context()
    assert context.get_start_method() == "forkserver"
    with ProcessPoolExecutor(1, mp_context=context) as pool:
        assert pool.submit(_compiled_kernels_ready).result() == [("float32", False), ("float32", True)]
    # and the caller's environment as it is now reaches the workers (the server has its own, older one)
    os.environ["CLSHADE_TEST_MARK"] = "now"
    try:
        with ProcessPoolExecutor(1, mp_context=context, initializer=batch._warm_up,
                                 initargs=(None, None, False, None, dict(os.environ))) as pool:
            assert pool.submit(_environment, "CLSHADE_TEST_MARK").result() == "now"
    finally:
        del os.environ["CLSHADE_TEST_MARK"]


def test_uint8_pixels_are_the_serial_frames_display_encoding(renderer):
    """pixels="uint8": each result is the (H, W, 4) uint8 array of the serial
    frame's display encoding (sRGB, clamped, rounded), computed here from
    the float colour with the sRGB formula, not with Frame.to_uint8."""
    jobs = animate.orbit(str(DEMO), 3, width=SIZE[0], height=SIZE[1])
    results = list(batch.render_many(jobs, workers=2, progress=False, pixels="uint8"))
    for got, want in zip(results, serial(renderer, jobs)):
        assert isinstance(got, np.ndarray) and got.dtype == np.uint8 and got.shape == (SIZE[1], SIZE[0], 4)
        c = np.clip(want.astype(np.float64), 0.0, 1.0)
        srgb = np.where(c[..., :3] <= 0.0031308, 12.92 * c[..., :3], 1.055 * c[..., :3] ** (1 / 2.4) - 0.055)
        expect = np.rint(np.concatenate([srgb, c[..., 3:]], axis=-1) * 255.0)
        # one level where the float32 encoding and this float64 one round a half-way value apart
        assert np.max(np.abs(got.astype(np.int16) - expect)) <= 1
        assert np.mean(got.astype(np.int16) != expect) < 1e-3
    # and exactly what the caller's own encoding of the serial frame gives (a video is unchanged by where it ran)
    frames = [renderer.render(*batch.resolve(j)[:3], **batch.resolve(j)[3]) for j in jobs]
    assert all(np.array_equal(got, f.to_uint8()) for got, f in zip(results, frames))
    with pytest.raises(ValidationError, match="pixels: expected 'frame' or 'uint8'"):
        batch.render_many(jobs, pixels="rgb")
    with pytest.raises(ValidationError, match="keep_gbuffer: a uint8 result has no G-buffer"):
        batch.render_many(jobs, pixels="uint8", keep_gbuffer=True)
