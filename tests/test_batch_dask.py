"""clshade.batch on a Dask LocalCluster (2 worker processes): frames bitwise
equal to serial rendering, and a run that loses a worker in the middle
still completes with the same frames (Dask reschedules the lost tasks)."""
from __future__ import annotations

import logging
import os
import signal
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip(
    "distributed", reason="Dask is not installed (pip install 'clshade[dask]'): the Dask batch tests need it")

from clshade import animate, batch  # noqa: E402

DEMO = Path(__file__).resolve().parents[1] / "scenes" / "demo.toml"


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
    c = distributed.Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


def _serial(renderer, jobs):
    out = []
    for job in jobs:
        scene, w, h, kwargs = batch.resolve(job)
        out.append(renderer.render(scene, w, h, **kwargs).color)
    return out


def test_dask_frames_bitwise_equal_to_serial_and_a_killed_worker_is_survived(client, renderer):
    jobs = animate.orbit(str(DEMO), 12, width=240, height=180)
    pids = client.run(os.getpid)                  # {worker address: its process id}
    assert len(pids) == 2
    results = []
    killed = None
    for frame in batch.render_many(jobs, client=client, progress=False, window=6):
        results.append(frame)
        if killed is None:
            # jobs are in flight on both workers now: kill one of them outright
            address, killed = sorted(pids.items())[0]
            os.kill(killed, signal.SIGKILL)
    assert len(results) == len(jobs)
    assert killed not in client.run(os.getpid).values()   # that process is gone (the nanny made a new one)
    for got, want in zip(results, _serial(renderer, jobs)):
        assert np.array_equal(got.color, want)


def test_dask_failed_job_reported_with_its_index(client):
    jobs = [batch.Job(str(DEMO), 32, 24), batch.Job(str(DEMO), 32, 24, settings={"specular": "cook"})]
    results = list(batch.render_many(jobs, client=client, progress=False, on_error="yield"))
    assert results[0].color.shape == (24, 32, 4)
    assert isinstance(results[1], batch.JobError) and results[1].index == 1 and "specular" in results[1].message


def test_workers_and_client_together_refused(client):
    from clshade.errors import ValidationError
    with pytest.raises(ValidationError, match="workers: give workers"):
        batch.render_many([batch.Job(str(DEMO))], client=client, workers=2)
