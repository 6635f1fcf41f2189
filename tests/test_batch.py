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

        def submit(self, index, job, device, keep):
            f = Future()
            f.set_result((index, index))
            self.outstanding += 1
            self.peak = max(self.peak, self.outstanding)
            return f

        @staticmethod
        def wait(futures):
            return set(list(futures)[:1])

        def close(self):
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
        batch.resolve(batch.Job(str(DEMO), camera="front"))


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
