"""What the runner's ways of running jobs (in this process, a process pool, Ray) share:
the claims on the jobs this process runs, a job's checkpoint folder and an error's text.
"""

from __future__ import annotations

import sqlite3
import traceback
from pathlib import Path

from biris._locations import join as join_location
from biris._locations import remove as remove_location
from biris.errors import InputError
from biris.experiments.kinds import get_kind
from biris.experiments.store import Store
from biris.experiments.sweep import Job


def error_text(err: BaseException) -> str:
    """A failed job's error as the store keeps it: the exception and its traceback's end."""
    tb = "".join(traceback.format_exception(type(err), err, err.__traceback__))
    return f"{type(err).__name__}: {err}\n{tb[-4000:]}"


def checkpoint_dir(store: Store, job: Job, root: str | None = None) -> str | None:
    """ROOT/<job_id> of a job whose kind keeps a checkpoint for it (ROOT: ``root``, by
    default the folder STORE.checkpoints beside the store, made absolute for jobs on other
    nodes)."""
    if not get_kind(job.kind).keeps_checkpoint(job.params):
        return None
    if root is None:
        if store.path == ":memory:":
            return None
        root = str(Path(store.path + ".checkpoints").absolute())
    return join_location(root, job.job_id)


def clear_checkpoint(path: str | None) -> None:
    """Delete a recorded job's checkpoint folder (None: it had none)."""
    if path is not None:
        remove_location(path)


class Claims:
    """The jobs this process claimed and has not finished, all put back to pending on an
    interrupt: also one claimed a moment before it reached a worker (a job is listed
    before its claim, and a release touches only a job this process holds)."""

    def __init__(self, store: Store):
        self.store, self.jobs = store, {}

    def claim(self, job: Job) -> bool:
        self.jobs[job.job_id] = job
        if self.store.claim(job):
            return True
        del self.jobs[job.job_id]
        return False

    def done(self, job: Job) -> None:
        self.jobs.pop(job.job_id, None)

    def release_all(self) -> None:
        for job in self.jobs.values():
            try:
                self.store.release(job)
            except (sqlite3.Error, InputError):  # e.g. a full disk: the error that stopped
                pass  # the sweep is the one to tell; a dead owner's job is pending anyway
