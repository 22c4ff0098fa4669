"""The Ray backend: one Ray task per job on a local Ray instance (listening on 127.0.0.1
only) or the cluster at ``address``, as many at once as the cluster's CPUs and GPUs hold,
their progress sent back through a Ray queue on the driver's node.
"""

from __future__ import annotations

import contextlib
import os

from biris.errors import InputError
from biris.experiments._jobs import Claims, checkpoint_dir, error_text
from biris.experiments.kinds import execute
from biris.experiments.sweep import Job


def _ray_execute(job: dict, queue, checkpoint_dir: str | None = None, gpu_share: float = 0.0):
    """A Ray task: run the job (resuming from ``checkpoint_dir`` if it holds a checkpoint),
    sending its progress through a Ray queue to the driver; its info names the node and
    the resources Ray gave it."""
    import ray

    if 0 < gpu_share < 1:  # JAX takes 75 % of a GPU at start: leave the other jobs theirs
        os.environ.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", f"{0.9 * gpu_share:.3f}")
    job_id = job["job_id"]

    def report(fraction, message):
        try:
            queue.put_nowait((job_id, fraction, message))
        except Exception:  # a full or closed queue, or one lost with its node: no matter
            pass

    result = execute(job, checkpoint_dir, report)
    context = ray.get_runtime_context()
    result.info["ray_node"] = context.get_node_id()
    result.info["ray_resources"] = context.get_assigned_resources()
    return result


def _init_local_ray(ray, workers: int) -> None:
    """Start a Ray instance for this sweep alone, every server of it listening on
    127.0.0.1 only. Ray turns a node address of 127.0.0.1 into the machine's outside
    address unless clusters are off (its setting for machines that cannot host one), so it
    is off while this instance starts: nothing from another machine can reach it."""
    from ray._private import ray_constants

    kwargs = dict(
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
        num_cpus=workers,
        _node_ip_address="127.0.0.1",
    )
    old = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        ray.init(**kwargs)
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = old


def _task_options(resources: dict, retries: int) -> dict:
    """``ray.remote`` options of a job's task (a GPU task gets a fresh worker process, Ray's
    default, so that JAX starts on the GPU Ray gave it and frees it at the end)."""
    opts = {
        "num_cpus": 1 if resources.get("num_cpus") is None else resources["num_cpus"],
        "max_retries": retries,
    }
    if resources.get("num_gpus"):
        opts["num_gpus"] = resources["num_gpus"]
    return opts


def _check_feasible(ray, opts: dict) -> None:
    """A job that asks for more CPUs or GPUs than the Ray cluster has would wait forever."""
    have = ray.cluster_resources()
    for key, name in (("num_cpus", "CPU"), ("num_gpus", "GPU")):
        if opts.get(key, 0) > have.get(name, 0):
            flag = "--cpus-per-job" if name == "CPU" else "--gpus-per-job"
            raise InputError(
                f"{flag} {opts[key]:g}: the Ray cluster has {have.get(name, 0):g} "
                f"{name}s in all, so no job could start"
            )


def run_ray(
    todo,
    store,
    finish,
    workers,
    address,
    retries,
    bar,
    root=None,
    resources=None,
    may_start=lambda: True,
) -> list[Job]:
    """Run ``todo`` as Ray tasks, as many at once as the cluster's CPUs and GPUs hold (a
    job is claimed when its task is submitted, so another driver sharing the store takes
    the rest); returns the jobs not started because ``may_start()`` said no."""
    try:
        import ray
        from ray.util.queue import Queue
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
    except ImportError:
        raise InputError("--backend ray needs Ray: python -m pip install -e '.[ray]'") from None
    resources = resources or {}
    started_here = not ray.is_initialized()
    if started_here:
        if address is None:
            _init_local_ray(ray, workers)
        else:
            ray.init(
                address=address,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
            )
    refs, claims = {}, Claims(store)
    try:
        opts = _task_options(resources, retries)
        _check_feasible(ray, opts)
        # the progress queue lives on the driver's node, so that losing a worker node does
        # not lose it
        here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=True)
        queue = Queue(maxsize=10_000, actor_options={"num_cpus": 0, "scheduling_strategy": here})
        remote = ray.remote(**opts)(_ray_execute)
        share = opts.get("num_gpus", 0.0)
        pending = list(todo)

        def capacity() -> int:  # jobs the cluster runs at once (nodes may join or leave)
            have = ray.cluster_resources()
            n = have.get("CPU", 0) / opts["num_cpus"]
            if share:
                n = min(n, have.get("GPU", 0) / share)
            return max(1, int(n + 1e-9))

        def submit():
            room = capacity()
            while pending and len(refs) < room and may_start():
                job = pending.pop(0)
                if claims.claim(job):
                    ck = checkpoint_dir(store, job, root)
                    payload = job.to_json() | {"job_id": job.job_id}
                    refs[remote.remote(payload, queue, ck, share)] = (job, ck)

        submit()
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1, timeout=0.5)
            try:
                n = queue.qsize()
                messages = queue.get_nowait_batch(n) if n else []
            except Exception:  # the queue's actor is gone: the jobs go on, unseen
                messages = []
            for job_id, fraction, message in messages:
                bar.job_progress(job_id, fraction, message)
            for ref in done:
                job, ck = refs.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as err:  # RayTaskError wraps the job's own exception
                    finish(job, err=error_text(err))
                else:
                    finish(job, result, ck=ck)
                claims.done(job)
            submit()
        with contextlib.suppress(Exception):
            queue.shutdown()
        return pending
    except BaseException:  # Ctrl-C, SIGTERM: the jobs in flight are pending again
        claims.release_all()
        raise
    finally:
        if started_here:
            ray.shutdown()
