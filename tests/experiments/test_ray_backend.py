"""The Ray backend: the resources a job asks for reach its task, and a Ray instance that a
sweep starts itself listens on 127.0.0.1 only."""

import pytest

from biris.experiments import Store, _ray, expand, run_sweep

ray = pytest.importorskip("ray")

# one xdist worker runs every test that starts Ray: two Ray instances on one machine clash
pytestmark = pytest.mark.xdist_group("ray")


def synthetic(**top):
    return expand(
        {"name": "s", "kind": "synthetic", "seeds": 2, "fixed": {"curve_points": 2}, **top}
    )


@pytest.fixture
def fake_gpu_ray():
    """A local Ray instance on this CPU machine that declares one GPU: enough to schedule
    GPU requests (nothing here runs on a GPU)."""
    ray.init(num_cpus=2, num_gpus=1, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_cpus_and_gpus_per_job_reach_the_ray_task(tmp_path, fake_gpu_ray):
    with Store(tmp_path / "r.db") as st:
        out = run_sweep(
            synthetic(), st, backend="ray", progress=False, cpus_per_job=0.5, gpus_per_job=0.25
        )
        assert out.ran == 2 and not out.failed
        for job in st.jobs("s"):
            assert job["info"]["ray_resources"] == {"CPU": 0.5, "GPU": 0.25}
        # the sweep file's settings, when the command line gives none
        out = run_sweep(
            synthetic(name="t", seeds=[5], cpus_per_job=1, gpus_per_job=1),
            st,
            backend="ray",
            progress=False,
        )
        (job,) = st.jobs("t")
        assert job["info"]["ray_resources"] == {"CPU": 1.0, "GPU": 1.0}
        # and by default one CPU, no GPU
        run_sweep(synthetic(name="u", seeds=[7]), st, backend="ray", progress=False)
        assert st.jobs("u")[0]["info"]["ray_resources"] == {"CPU": 1.0}
        # a request no node of the cluster can meet would wait forever: refused
        with pytest.raises(ValueError, match="--gpus-per-job 2: the Ray cluster has 1 GPUs"):
            run_sweep(synthetic(name="v", seeds=[9]), st, backend="ray", gpus_per_job=2)
        assert st.counts("v")["running"] == 0


@pytest.mark.parametrize("value", [0, -1, 1.5, float("inf"), float("nan")])
def test_bad_cpus_per_job_are_refused(tmp_path, value):
    with Store(tmp_path / "r.db") as st:
        with pytest.raises(ValueError, match="cpus_per_job must"):
            run_sweep(synthetic(), st, backend="ray", cpus_per_job=value)
        with pytest.raises(ValueError, match="are for --backend ray"):
            run_sweep(synthetic(), st, gpus_per_job=0.5)


def test_a_ray_instance_the_sweep_starts_listens_on_localhost_only(tmp_path, monkeypatch):
    psutil = pytest.importorskip("psutil")
    seen = {}
    start = _ray._init_local_ray

    def start_and_look(ray_module, workers):
        start(ray_module, workers)
        ours = {p.pid for p in psutil.Process().children(recursive=True)}
        seen["addresses"] = {
            c.laddr.ip
            for c in psutil.net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN and c.pid in ours
        }
        seen["nodes"] = {n["NodeManagerAddress"] for n in ray_module.nodes()}

    monkeypatch.setattr(_ray, "_init_local_ray", start_and_look)
    assert not ray.is_initialized()
    with Store(tmp_path / "r.db") as st:
        out = run_sweep(synthetic(), st, backend="ray", workers=1, progress=False)
    assert out.ran == 2 and not ray.is_initialized()  # it stopped the instance it started
    assert seen["nodes"] == {"127.0.0.1"}
    assert seen["addresses"] and seen["addresses"] <= {"127.0.0.1", "::ffff:127.0.0.1"}
