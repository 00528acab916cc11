"""The operator's worker (fiberfill.blender.job.FillJob) runs a real fill; cancel stops it.

No Blender needed: the job is plain Python; the modal operator around it needs Blender's
event loop, which tests/test_blender.py cannot run (bpy in the background has none).
"""

from __future__ import annotations

import time

import fiberfill as ff
from fiberfill.blender.job import FillJob

SHAPE = ff.builtin("sphere")


def test_job_runs_a_fill_to_the_end_and_reports_progress():
    job = FillJob(SHAPE, {"count": 64, "rng": 1, "resolution": 32}).start()
    job.join(120)
    assert not job.running and job.error is None and not job.cancelled
    assert job.result.n_fibers == 64
    assert job.stage == "fit" and job.fraction == 1.0


def test_cancel_stops_the_fill_at_its_next_progress_report():
    job = FillJob(SHAPE, {"count": 40000, "rng": 1, "resolution": 32})
    job.cancel()  # before it starts: the first report stops it
    t = time.perf_counter()
    job.start().join(120)
    assert not job.running and job.cancelled
    assert job.result is None and job.error is None
    assert time.perf_counter() - t < 120


def test_job_keeps_the_libraries_error_for_the_operator():
    job = FillJob(SHAPE, {"fill_fraction": 2.0}).start()
    job.join(60)
    assert isinstance(job.error, ff.FiberfillError) and "fill fraction" in str(job.error)
