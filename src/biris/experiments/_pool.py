"""The local backend's process pool: ``workers`` spawned processes, each running one job
at a time, their progress sent back through a queue, all of them exiting with the sweep.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from biris.experiments._jobs import Claims, checkpoint_dir, error_text
from biris.experiments.kinds import execute
from biris.experiments.sweep import Job

_QUEUE = None


def _exit_with_parent(parent: int) -> None:
    """In a helper process of the pool: exit once the sweep ``parent`` that started it is
    gone (killed, Ctrl-C), rather than run on with nobody to write its results. The pid
    comes from the parent: read here, it could already be init's."""

    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _init_worker(queue, parent: int) -> None:
    global _QUEUE
    _QUEUE = queue
    _exit_with_parent(parent)


def _pool_execute(job: dict, ck: str | None):
    job_id = job.get("job_id")

    def report(fraction, message):
        if _QUEUE is not None:
            _QUEUE.put((job_id, fraction, message))

    return execute(job, ck, report)


def run_pool(todo, store, finish, workers, bar, may_start, root=None) -> list[Job]:
    """Run ``todo`` on ``workers`` processes; returns the jobs not started because
    ``may_start()`` said no."""
    from multiprocessing.managers import SyncManager

    ctx = mp.get_context("spawn")  # JAX and fork do not mix
    manager = SyncManager(ctx=ctx)
    manager.start(_exit_with_parent, (os.getpid(),))  # its server, too, exits with the sweep
    try:
        queue = manager.Queue()
        pool = ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_init_worker, initargs=(queue, os.getpid())
        )
        running, pending, claims = {}, list(todo), Claims(store)
        try:

            def submit():  # claim a job only when a worker is free: "running" means running
                while pending and len(running) < workers and may_start():
                    job = pending.pop(0)
                    if claims.claim(job):
                        ck = checkpoint_dir(store, job, root)
                        payload = job.to_json() | {"job_id": job.job_id}
                        running[pool.submit(_pool_execute, payload, ck)] = (job, ck)

            submit()
            while running:
                done, _ = wait(list(running), timeout=0.5, return_when=FIRST_COMPLETED)
                while not queue.empty():
                    job_id, fraction, message = queue.get_nowait()
                    bar.job_progress(job_id, fraction, message)
                for fut in done:
                    job, ck = running.pop(fut)
                    try:
                        result = fut.result()
                    except Exception as err:
                        finish(job, err=error_text(err))
                    else:
                        finish(job, result, ck=ck)
                    claims.done(job)
                submit()
        except BaseException:  # Ctrl-C, SIGTERM: the jobs in flight are pending again
            claims.release_all()
            # stop the workers now (ProcessPoolExecutor has no public way before 3.14)
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
    finally:
        manager.shutdown()
    return pending
