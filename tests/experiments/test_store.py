"""The results store: atomic records, version check, export and import."""

import math
import sqlite3

import pytest

from biris.experiments import JobResult, Store, expand
from biris.experiments.store import TABLES


def sweep(n=2):
    return expand({"name": "s", "kind": "synthetic", "seeds": n, "grid": {"mean": [0.0, 1.0]}})


def result(job):
    return JobResult(
        metrics=[
            ("x", job.seeds[0], "a", 1.5),
            ("x", job.seeds[0], "nan", math.nan),
            ("x", job.seeds[0], "inf", math.inf),
        ],
        curves=[("x", job.seeds[0], "y", t, t * 0.5) for t in range(3)],
        info={"wall_s": 0.25},
    )


def test_record_marks_done_with_every_row(tmp_path):
    sw = sweep()
    with Store(tmp_path / "r.db") as st:
        st.add_sweep(sw)
        assert st.counts("s") == {"pending": 4, "running": 0, "done": 0, "failed": 0}
        job = sw.jobs[0]
        assert st.claim(job)
        assert st.counts("s")["running"] == 1
        st.record(job, result(job), "abc")
        assert st.status()[job.job_id] == "done"
        assert not st.claim(job)  # done jobs are never run again
        got = {r["name"]: r["value"] for r in st.metrics(job.job_id)}
        assert got["a"] == 1.5 and got["nan"] is None and got["inf"] == math.inf
        assert [r["value"] for r in st.curves(job.job_id)] == [0.0, 0.5, 1.0]
        j = st.jobs("s", status="done")[0]
        assert j["git_revision"] == "abc" and j["wall_s"] == 0.25 and j["attempts"] == 1


def test_failed_transaction_leaves_nothing(tmp_path):
    sw = sweep()
    with Store(tmp_path / "r.db") as st:
        st.add_sweep(sw)
        job = sw.jobs[0]
        st.claim(job)
        bad = result(job)
        bad.curves.append(("x", job.seeds[0], "y", 0, 9.0))  # duplicate key: the insert fails
        with pytest.raises(sqlite3.IntegrityError):
            st.record(job, bad)
        assert st.metrics(job.job_id) == [] and st.curves(job.job_id) == []
        assert st.status()[job.job_id] == "running"


def test_a_dead_owner_releases_its_job(tmp_path):
    sw = sweep()
    with Store(tmp_path / "r.db") as st:
        st.add_sweep(sw)
        job = sw.jobs[0]
        st.db.execute(
            "UPDATE jobs SET status='running', owner=? WHERE job_id=?",
            (f"{__import__('socket').gethostname()}:999999999", job.job_id),
        )
        assert st.claim(job)  # pid 999999999 does not exist


def test_incompatible_store_is_refused_untouched(tmp_path):
    p = tmp_path / "old.db"
    with Store(p) as st:
        st.db.execute("UPDATE meta SET value = '0' WHERE key = 'schema_version'")
    before = p.read_bytes()
    with pytest.raises(ValueError, match="incompatible version.*schema 0"):
        Store(p)
    assert p.read_bytes() == before
    junk = tmp_path / "junk.db"
    junk.write_text("not a database at all, just text" * 10)
    with pytest.raises(ValueError, match="not a biris store"):
        Store(junk)
    with pytest.raises(ValueError, match="does not exist"):
        Store(tmp_path / "missing.db", create=False)
    assert not (tmp_path / "missing.db").exists()


def test_csv_export_round_trips_and_parquet_is_readable(tmp_path):
    sw = sweep()
    with Store(tmp_path / "r.db") as st:
        st.add_sweep(sw)
        for job in sw.jobs[:3]:
            st.claim(job)
            st.record(job, result(job))
        st.fail(sw.jobs[3], "RuntimeError: boom")
        st.export(tmp_path / "csv")
        st.export(tmp_path / "pq", "parquet")
        rows = {t: st.rows(t) for t in TABLES}
    back = Store.from_export(tmp_path / "csv")
    for t in TABLES:
        assert back.rows(t) == rows[t], t
    # a job running when the export was taken is pending in the imported store
    with Store(tmp_path / "r.db") as st:
        st.claim(sw.jobs[3])
        st.export(tmp_path / "live")
    assert Store.from_export(tmp_path / "live").status()[sw.jobs[3].job_id] == "pending"
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "pq" / "metrics.parquet")
    assert table.num_rows == len(rows["metrics"])
    assert set(table.column_names) == {"job_id", "variant", "seed", "name", "value"}
    with pytest.raises(ValueError, match="missing"):
        Store.from_export(tmp_path)
    with pytest.raises(ValueError, match="format must be"):
        back.export(tmp_path / "x", "xlsx")
    with pytest.raises(ValueError, match="digits must be"):
        back.export(tmp_path / "x", digits=0)
    # wide metrics: one row per (job, variant, seed), a column per metric name
    header = (tmp_path / "csv" / "metrics.csv").read_text().splitlines()[0]
    assert header == "job_id,variant,seed,a,inf,nan"
    # fewer digits: the same rows but for the values' last digits
    st3 = Store(tmp_path / "r.db")
    st3.db.execute("UPDATE metrics SET value = 1.0 / 3 WHERE name = 'a'")
    st3.export(tmp_path / "short", digits=4)
    short = Store.from_export(tmp_path / "short")
    assert {r[4] for r in short.rows("metrics") if r[3] == "a"} == {0.3333}


def test_prune_drops_jobs_no_sweep_holds(tmp_path):
    with Store(tmp_path / "p.db") as st:
        old = sweep()
        st.add_sweep(old)
        for job in old.jobs:
            st.claim(job)
            st.record(job, result(job))
        new = expand({"name": "s", "kind": "synthetic", "seeds": 2, "grid": {"mean": [0.0, 5.0]}})
        st.add_sweep(new)  # same name: the mean=1 jobs leave the sweep
        assert st.prune() == 2
        assert len(st.rows("jobs")) == 4 and st.prune() == 0
        kept = {j.job_id for j in new.jobs}
        assert {r[0] for r in st.rows("metrics")} <= kept


def test_forget_drops_a_sweep_not_the_jobs_another_holds(tmp_path):
    with Store(tmp_path / "f.db") as st:
        small = expand({"name": "small", "kind": "synthetic", "seeds": 2, "seed_group": 1})
        big = expand({"name": "big", "kind": "synthetic", "seeds": 4, "seed_group": 1})
        for sw in (small, big):
            st.add_sweep(sw)
        assert {j.job_id for j in small.jobs} < {j.job_id for j in big.jobs}
        assert st.forget("small") == 2
        assert [s["sweep"] for s in st.sweeps()] == ["big"]
        assert st.prune() == 0  # big still holds every job small had
        assert len(st.rows("jobs")) == 4
        with pytest.raises(ValueError, match=r"no sweep 'bg'.*did you mean 'big'"):
            st.forget("bg")
        st.forget("big")
        assert st.prune() == 4 and st.rows("jobs") == []


def test_check_finds_what_biris_never_writes(tmp_path):
    sw = sweep()
    with Store(tmp_path / "c.db") as st:
        st.add_sweep(sw)
        job = sw.jobs[0]
        st.claim(job)
        st.record(job, result(job))
        assert st.jobs("s", status="done")[0]["info"]["result_rows"] == [3, 3]
        st.check()
        st.db.execute("DELETE FROM curves WHERE step = 2")
        with pytest.raises(ValueError, match=r"3 of 3 metric rows, 2 of 3 curve rows"):
            st.check()
        st.db.execute("INSERT INTO curves VALUES ('gone', 'x', 0, 'y', 0, 1.0)")
        with pytest.raises(ValueError, match=r"curve rows of no job: 1 \(first: gone\)"):
            st.check()


def test_a_full_disk_fails_the_write_not_the_store(tmp_path):
    """SQLite rolls a write that did not fit back itself; the error says the disk is
    full (not "cannot rollback - no transaction is active") and the store is as before."""
    from biris.experiments.schema import DiskFull

    sw = sweep()
    with Store(tmp_path / "f.db") as st:
        st.add_sweep(sw)
        job = sw.jobs[0]
        st.claim(job)
        st.db.execute("PRAGMA max_page_count = 1")  # the file's size: no page more
        big = JobResult(metrics=[("x", 0, f"m{i}", 1.0) for i in range(5000)])
        with pytest.raises(DiskFull, match="the disk is full .*the store is intact"):
            st.record(job, big)
        assert st.metrics(job.job_id) == [] and st.status()[job.job_id] == "running"
        st.check()


def test_an_empty_file_is_not_a_store(tmp_path):
    empty = tmp_path / "e.db"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match=r"is an empty file \(0 bytes\)"):
        Store(empty)
    assert empty.read_bytes() == b""
