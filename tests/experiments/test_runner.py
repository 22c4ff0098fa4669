"""The runner on both backends: skipping finished jobs, failures, equal rows everywhere."""

import io
import os
import socket

import pytest

from biris.experiments import Store, expand, run_sweep, runner
from biris.experiments.kinds import SyntheticKind
from biris.experiments.runner import SweepProgress
from biris.experiments.store import TABLES


def synthetic(**fixed):
    fixed = {"curve_points": 5, **fixed}
    return expand(
        {
            "name": "s",
            "kind": "synthetic",
            "seeds": 4,
            "seed_group": 2,
            "fixed": fixed,
            "grid": {"mean": [0.0, 1.0, 2.0]},
        }
    )


def content(st):
    """What must agree between runs: every table but the timing/owner columns of jobs."""
    out = {t: st.rows(t) for t in TABLES if t != "jobs"}
    out["jobs"] = st.rows(
        "jobs", ["job_id", "kind", "label", "params", "seeds", "version", "status", "error"]
    )
    return out


def test_in_process_and_pool_give_the_same_rows(tmp_path):
    with Store(tmp_path / "a.db") as a, Store(tmp_path / "b.db") as b:
        out = run_sweep(synthetic(), a, workers=1, progress=False)
        assert (out.total, out.skipped, out.ran, out.failed) == (6, 0, 6, [])
        run_sweep(synthetic(), b, workers=2, progress=False)
        assert content(a) == content(b)
        assert a.counts("s")["done"] == 6
        again = run_sweep(synthetic(), a, workers=1, progress=False)
        assert (again.skipped, again.ran) == (6, 0)
        assert [j["attempts"] for j in a.jobs("s")] == [1] * 6


def test_failures_are_recorded_and_retried_on_the_next_run(tmp_path):
    with Store(tmp_path / "f.db") as st:
        out = run_sweep(synthetic(fail=True), st, workers=1, progress=False)
        assert len(out.failed) == 6 and "synthetic failure" in out.failed[0][1]
        assert st.counts("s")["failed"] == 6
        assert "RuntimeError: synthetic failure" in st.jobs("s")[0]["error"]
        assert "2 jobs" not in out.summary() and "failed: synthetic" in out.summary()
        again = run_sweep(synthetic(fail=True), st, workers=1, progress=False)
        assert again.ran == 6 and st.jobs("s")[0]["attempts"] == 2


@pytest.mark.parametrize("workers", [1, 2])
def test_stop_after_starts_no_job_once_its_time_has_passed(tmp_path, workers, monkeypatch):
    """Jobs started before the time finish and are recorded; the rest stay pending, and the
    next run starts them."""
    sweep = synthetic()
    with Store(tmp_path / "t.db") as st:
        none = run_sweep(sweep, st, workers=workers, progress=False, stop_after_s=0)
        assert (none.ran, none.not_started) == (0, 6) and st.counts("s")["done"] == 0
        assert "6 not started (the --stop-after time had passed)" in none.summary()
        # a clock on which each finished job takes 10 s: the first `workers` jobs start at
        # once, and once one has finished the 5 s are up
        monkeypatch.setattr(runner, "_clock", lambda: 10.0 * st.counts("s")["done"])
        out = run_sweep(sweep, st, workers=workers, progress=False, stop_after_s=5)
        assert (out.ran, out.not_started, out.failed) == (workers, 6 - workers, [])
        assert st.counts("s") == {
            "pending": 6 - workers,
            "running": 0,
            "done": workers,
            "failed": 0,
        }
        monkeypatch.undo()
        rest = run_sweep(sweep, st, workers=workers, progress=False)
        assert (rest.skipped, rest.ran, rest.not_started) == (workers, 6 - workers, 0)
        assert "not started" not in rest.summary()


@pytest.mark.parametrize("workers", [1, 2])
def test_stop_after_does_not_count_jobs_another_process_took(tmp_path, workers, monkeypatch):
    """Two processes share a store: of the jobs this one leaves for --stop-after, those the
    other has finished or is running are not "not started" (the next run would not start
    them); only the pending rest is."""
    sweep = synthetic()
    with Store(tmp_path / "t.db") as st:
        st.add_sweep(sweep)
        other = f"{socket.gethostname()}:{os.getppid()}"  # a live process, not this one
        # the other process has run the last two jobs and is running the one before
        for job in sweep.jobs[-2:]:
            st.db.execute("UPDATE jobs SET status = 'done' WHERE job_id = ?", (job.job_id,))
        st.db.execute(
            "UPDATE jobs SET status = 'running', owner = ? WHERE job_id = ?",
            (other, sweep.jobs[-3].job_id),
        )
        st.db.commit()
        # once this process has finished a job (10 s on this clock), the 5 s are up
        ran_here = {"n": 0}
        real = st.record

        def record(*args, **kwargs):
            ran_here["n"] += 1
            real(*args, **kwargs)

        monkeypatch.setattr(st, "record", record)
        monkeypatch.setattr(runner, "_clock", lambda: 10.0 * ran_here["n"])
        out = run_sweep(sweep, st, workers=workers, progress=False, stop_after_s=5)
        # it ran `workers` of the first three jobs; the others were taken, or stay pending
        assert out.ran == workers and out.not_started == 3 - workers
        assert f"{3 - workers} not started" in out.summary()
        assert st.counts("s") == {
            "pending": 3 - workers,
            "running": 1,
            "done": 2 + workers,
            "failed": 0,
        }


def test_bad_runner_arguments(tmp_path):
    with Store(tmp_path / "x.db") as st:
        with pytest.raises(ValueError, match="backend must be one of"):
            run_sweep(synthetic(), st, backend="slurm")
        with pytest.raises(ValueError, match="workers must be"):
            run_sweep(synthetic(), st, workers=0)
        with pytest.raises(ValueError, match="--address is for --backend ray"):
            run_sweep(synthetic(), st, address="auto")
        with pytest.raises(ValueError, match="stop-after must be a time >= 0"):
            run_sweep(synthetic(), st, stop_after_s=-1)
        assert st.sweeps() == []  # nothing registered


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_line_counts_jobs(tmp_path):
    buf = io.StringIO()
    with Store(tmp_path / "p.db") as st:
        run_sweep(synthetic(), st, workers=1, stream=buf)
    text = buf.getvalue()
    assert "[s] 0/6 jobs done, 0 failed" in text and "[s] 6/6 jobs done, 0 failed" in text
    assert "ETA" in text


class CheckpointingKind(SyntheticKind):
    """Synthetic jobs given a checkpoint folder where their mean is > 0, one at a time."""

    name = "checkpointing"
    default_workers = 1

    def keeps_checkpoint(self, params):
        return params["mean"] > 0

    def run(self, params, seeds, context):
        out = super().run(params, seeds, context)
        out.info["checkpoint_dir"] = context.checkpoint_dir
        return out


def test_a_kind_decides_its_checkpoint_folder_and_its_workers(tmp_path):
    sweep = expand(
        {"name": "c", "kind": "test_runner:CheckpointingKind", "grid": {"mean": [0.0, 1.0]}}
    )
    assert runner.default_workers(sweep.kind) == 1
    assert runner.default_workers("synthetic") == max(1, os.cpu_count() or 1)
    with Store(tmp_path / "c.db") as st:
        assert run_sweep(sweep, st, progress=False).ran == 2  # one at a time, in this process
        given = {j["params"]["mean"]: j["info"]["checkpoint_dir"] for j in st.jobs("c")}
    assert given == {0.0: None, 1.0: str(tmp_path / "c.db.checkpoints" / sweep.jobs[1].job_id)}


def test_a_jobs_events_end_its_line_of_progress():
    """Events of one name go together, in the order they first come, whatever the kind."""
    events = [
        {"event": "diverged", "text": "seed 1: loss became nan", "seed": 1},
        {"event": "restarted", "text": "on node b"},
        {"event": "diverged", "text": "seed 3: loss became inf"},
    ]
    assert runner.events_text(events) == (
        ", diverged (seed 1: loss became nan; seed 3: loss became inf), restarted (on node b)"
    )
    assert runner.events_text([]) == ""


def test_progress_line_counts_other_processes_work(tmp_path):
    """Two processes on one store: each line counts the jobs the other finished, and the
    ETA shares the remaining jobs among them."""
    store = {"done": 1, "elsewhere": 0}  # what the shared store says
    bar = SweepProgress(
        "s",
        6,
        done=1,
        stream=io.StringIO(),
        workers=1,
        poll=lambda: (store["done"], store["elsewhere"]),
    )
    bar.start -= 100.0  # one job took 100 s here
    store.update(done=3, elsewhere=1)  # the other process finished one too
    bar.job_finished("a", True)
    assert "[s] 3/6 jobs done" in bar.out.getvalue() and bar.eta() == pytest.approx(150, 0.01)
    # a process that starts between two finished jobs is seen at the next poll
    bar = SweepProgress(
        "s",
        6,
        stream=Terminal(),
        workers=1,
        every_s=0.0,
        poll_every_s=0.0,
        poll=lambda: (store["done"], store["elsewhere"]),
    )
    bar.show(force=True)
    store.update(elsewhere=2)
    bar.start -= 100.0
    bar.job_progress("b", 0.5, "")  # half a job in 100 s: 200 s a job, 2.5 jobs left
    assert bar.elsewhere == 2 and bar.eta() == pytest.approx(200 * 2.5 / 3, 0.01)
    sweep = synthetic()
    with Store(tmp_path / "o.db") as st:
        st.add_sweep(sweep)
        other = f"{socket.gethostname()}:{os.getppid()}"  # a live process, not this one
        st.db.execute(
            "UPDATE jobs SET status = 'running', owner = ? WHERE job_id = ?",
            (other, sweep.jobs[0].job_id),
        )
        st.db.commit()
        assert st.running_elsewhere(j.job_id for j in sweep.jobs) == 1
        buf = io.StringIO()
        out = run_sweep(sweep, st, workers=1, stream=buf)
        assert out.ran == 5 and st.counts("s")["running"] == 1  # its job is left to it
        assert "[s] 5/6 jobs done" in buf.getvalue()


@pytest.mark.xdist_group("ray")  # with every other test that starts Ray
def test_ray_backend_gives_the_rows_of_the_local_one(tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)  # one instance for all
    try:
        with Store(tmp_path / "local.db") as a, Store(tmp_path / "ray.db") as b:
            run_sweep(synthetic(), a, workers=1, progress=False)
            out = run_sweep(synthetic(), b, backend="ray", progress=False)
            assert out.ran == 6 and not out.failed
            assert content(a) == content(b)
            buf = Terminal()  # a terminal gets the running job's progress every second
            out = run_sweep(synthetic(sleep_s=1.5), b, backend="ray", stream=buf)
            assert out.ran == 6 and "| synthetic" in buf.getvalue()  # a running job's progress
            failed = run_sweep(synthetic(fail=True), b, backend="ray", progress=False)
            assert len(failed.failed) == 6 and "synthetic failure" in failed.failed[0][1]
            # --stop-after: no job starts once its time has passed; they stay pending
            none = run_sweep(synthetic(curve_points=3), b, backend="ray", stop_after_s=0)
            assert (none.ran, none.not_started) == (0, 6) and b.counts("s")["pending"] == 6
        assert ray.is_initialized()  # a sweep leaves a Ray instance it did not start alone
    finally:
        ray.shutdown()
