"""The paper's Sec. 5.2 experiment: PG on a replay buffer, judged on that same buffer.

One *cell* is (task, buffer size m, a list of methods, a list of seeds). For every seed:

1. the behaviour policy pi_hat is the freshly initialised CNN (the seed fixes its init);
2. m trajectories are sampled from pi_hat (the seed fixes the buffer); every method of
   the cell trains on the same network and the same buffer (a paired comparison);
3. each method maximises J_hat_B (IS or WIS) minus alpha * L(pi, B) with Adam for a
   number of full-batch gradient steps;
4. for the trained policy we record J_hat on the same buffer, the exact J (forward DP
   over the enumerated MDP), the reuse error, eps1 (exact trajectory KL), eps2 = L(pi, B),
   the Theorem 4 bound at ``delta`` and whether it held.

Speed comes from sufficient statistics: a trajectory enters the
estimate only through its visit counts, and the CNN only sees each *distinct* state
image once per gradient step (the image aliases states), so
``log w_i = sum_{u,a} N_i[u, a] (log pi(a|u) - log pi_hat(a|u))`` over distinct images u.
Seeds and the methods that share an estimator are batched with ``jax.vmap``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from biris.errors import InputError
from biris.gridworld.cell import (
    CellResult,
    Method,
    check_cell,
    task_mdp,
)
from biris.gridworld.exact import exact_evaluation
from biris.gridworld.mdp import GridMDP
from biris.gridworld.policy import init_params, make_policy
from biris.gridworld.sampling import sample_visit_counts, sample_visit_counts_env
from biris.gridworld.training import Buffer, adam_init, log_weights, train_batch
from biris.ope import ordinary_is_from_weights, weighted_is_from_weights
from biris.regularizers import biris_penalty_from_weights


@dataclass(frozen=True)
class _Tables:
    """Device arrays of one task: distinct images and the state -> image map."""

    mdp: GridMDP
    images: jax.Array  # (U, 7, 7, 3)
    image_of_state: jax.Array  # (S,)
    state_to_image: jax.Array  # (S, U) one-hot, to aggregate counts


def _tables(mdp: GridMDP) -> _Tables:
    """Distinct images, padded with blank ones to a power of two (>= 32).

    Tasks whose image counts fall in one bucket share every compiled training function;
    padded images have no visits, so they change no estimate.
    """
    flat = mdp.obs.reshape(mdp.n_states, -1)
    unique, inverse = np.unique(flat, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    padded = max(32, 1 << (len(unique) - 1).bit_length())
    images = np.zeros((padded, *mdp.obs.shape[1:]), mdp.obs.dtype)
    images[: len(unique)] = unique.reshape(-1, *mdp.obs.shape[1:])
    one_hot = np.zeros((mdp.n_states, padded), np.float32)
    one_hot[np.arange(mdp.n_states), inverse] = 1.0
    return _Tables(mdp, jnp.asarray(images), jnp.asarray(inverse), jnp.asarray(one_hot))


def buffer_keys(seeds: Sequence[int], chunk: int) -> jax.Array:
    """Each seed's key for its chunk ``chunk`` of trajectories (network init uses numpy).

    Args:
      seeds: the seeds.
      chunk: the chunk's index (0, 1, ...).

    Returns:
      ``fold_in(fold_in(key(seed), 1), chunk)`` of each seed, stacked.
    """
    return _buffer_keys(jnp.asarray(seeds, jnp.uint32), chunk)


@jax.jit
def _buffer_keys(seeds, chunk):
    def one(seed):
        return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), 1), chunk)

    return jax.vmap(one)(seeds)


@partial(jax.jit, static_argnames="net")
def _behavior(net, images, image_of_state, params0):
    """Per seed: log pi_hat per image and pi_hat per state of the initial network."""
    logp_hat_u = jax.vmap(lambda p: jax.nn.log_softmax(net.apply(p, images)))(params0)
    return logp_hat_u, jnp.exp(logp_hat_u)[:, image_of_state]


@partial(jax.jit, static_argnames=("mdp", "m"))
def _sample(mdp, m, pi_hat, keys):
    return jax.vmap(lambda p, k: sample_visit_counts(mdp, p, m, k))(pi_hat, keys)


SAMPLE_CHUNK = 50  # trajectories per sampling call: buffers are prefixes of one stream
"""Trajectories per sampling call: a seed's buffers are prefixes of one stream of them."""


@functools.lru_cache(maxsize=16)
def _cached_tables(mdp: GridMDP) -> _Tables:
    return _tables(mdp)


@dataclass(frozen=True, eq=False)
class PreparedCell:
    """Behaviour networks, their exact returns and the trajectory streams of one task."""

    task: str
    seeds: tuple[int, ...]
    m: int  # trajectories held per seed: a multiple of SAMPLE_CHUNK
    init: str
    layout_seed: int | None
    tables: _Tables
    net: object
    params0: object
    logp_hat_u: jax.Array  # (N, U, A)
    pi_hat: jax.Array  # (N, S, A)
    base: object  # ExactEvaluation of pi_hat
    counts_u: jax.Array  # (N, m, U, A) visit counts per distinct image
    returns: jax.Array  # (N, m)


def prepare_cell(
    task: str,
    seeds: Sequence[int],
    m: int,
    *,
    init: str = "torch",
    sampler: str = "tables",
    layout_seed: int | None = None,
) -> PreparedCell:
    """The seeds' behaviour networks (numpy init) and at least m trajectories each.

    Trajectories come in chunks of ``SAMPLE_CHUNK`` per seed, chunk c with the key
    ``fold_in(fold_in(key(seed), 1), c)``: the buffer of size m is the first m
    trajectories of the seed's stream, so buffers of different sizes are nested and a
    cell alone or inside a grid trains on the same buffers (its numbers then agree to
    within float32 rounding: the grid's arrays have another shape).

    Args:
      task: the MiniGrid task id.
      seeds: the seeds (each fixes a network and a buffer).
      m: the trajectories needed per seed.
      init: ``"torch"`` or ``"flax"``.
      sampler: ``"tables"`` (fast) or ``"env"`` (the real gymnasium env).
      layout_seed: as in ``biris.gridworld.cell.task_mdp``.

    Returns:
      A ``PreparedCell``.
    """
    seeds = tuple(seeds)
    m_stream = -(-m // SAMPLE_CHUNK) * SAMPLE_CHUNK
    tables = _cached_tables(task_mdp(task, layout_seed))
    mdp = tables.mdp
    net = make_policy(init, mdp.n_actions)
    params0 = init_params(net, seeds)
    logp_hat_u, pi_hat = _behavior(net, tables.images, tables.image_of_state, params0)
    if sampler == "tables":
        chunks = [
            _sample(mdp, SAMPLE_CHUNK, pi_hat, buffer_keys(seeds, c))
            for c in range(m_stream // SAMPLE_CHUNK)
        ]
        counts = jnp.concatenate([b.counts for b in chunks], axis=1)
        returns = jnp.concatenate([b.returns for b in chunks], axis=1)
    else:
        env_seeds = np.random.SeedSequence(list(seeds)).generate_state(len(seeds))
        parts = [
            sample_visit_counts_env(
                task, np.asarray(pi_hat[i], np.float64), m_stream, int(s), mdp=mdp
            )
            for i, s in enumerate(env_seeds)
        ]
        counts = jnp.stack([p.counts for p in parts])
        returns = jnp.stack([p.returns for p in parts])
    counts_u = _aggregate(counts, tables.state_to_image)
    base = exact_evaluation(mdp, pi_hat)
    return PreparedCell(
        task,
        seeds,
        m_stream,
        init,
        layout_seed,
        tables,
        net,
        params0,
        logp_hat_u,
        pi_hat,
        base,
        counts_u,
        returns,
    )


@jax.jit
def _aggregate(counts, state_to_image):
    return jnp.einsum("nmsa,su->nmua", counts, state_to_image)


@dataclass
class _Group:
    """Runs of one family, estimator and training data: trained together, vmapped over
    (run, seed). A run is one policy of a method: a method that cross-fits has two."""

    family: str
    estimator: str
    train: str  # the key of the trajectories it trains on (see ``_split_masks``)
    runs: list[int]


# per split, the (trained on, judged on) data of each of a method's runs
_FOLDS = {"none": (("all", "all"),), "half": (("A", "B"),), "cross": (("A", "B"), ("B", "A"))}


def _split_masks(m_stream: int, m: int) -> dict[str, jax.Array]:
    """The buffer (``all``: its first m trajectories) and its halves ``A`` (the first
    floor(m / 2)) and ``B`` (the rest), as masks over the stream."""
    idx = jnp.arange(m_stream)
    return {"all": idx < m, "A": idx < m // 2, "B": (idx >= m // 2) & (idx < m)}


def run_cell(
    task: str,
    m: int,
    seeds: Sequence[int],
    methods: Sequence[Method],
    *,
    init: str = "torch",
    sampler: str = "tables",
    delta: float = 0.05,
    checkpoints: Sequence[int] | None = None,
    prepared: PreparedCell | None = None,
    layout_seed: int | None = None,
) -> CellResult | list[CellResult]:
    """Run every method on every seed of one (task, m) cell.

    The paired design: under one seed every method starts from the same behaviour network
    and trains on the same buffer. Each trained policy gets its exact J, its J_hat on the
    buffer it was trained on, and Theorem 4's terms.

    Args:
      task: the MiniGrid task id.
      m: the buffer size (trajectories, >= 2).
      seeds: the seeds.
      methods: the recipes (``paper_methods()`` for Table 1).
      init: ``"torch"`` or ``"flax"``.
      sampler: ``"tables"`` or ``"env"``.
      delta: Theorem 4's failure probability, in (0, 1).
      checkpoints: optional increasing step counts: the same training runs are evaluated
        after that many steps (the methods' own ``steps`` are then ignored).
      prepared: a ``prepare_cell`` result with at least m trajectories per seed, to reuse
        networks and buffers across the cells of one task (the results are the same).
      layout_seed: as in ``biris.gridworld.cell.task_mdp``.

    Returns:
      A ``CellResult``, or with ``checkpoints`` one per checkpoint.
    """
    args = check_cell(
        None if prepared is not None else task,
        m,
        seeds,
        methods,
        init=init,
        sampler=sampler,
        delta=delta,
        checkpoints=checkpoints,
        layout_seed=layout_seed,
    )
    m, seeds, methods, delta = args["m"], args["seeds"], args["methods"], args["delta"]
    checkpoints = None if args["checkpoints"] is None else list(args["checkpoints"])
    if prepared is None:
        prepared = prepare_cell(task, seeds, m, init=init, sampler=sampler, layout_seed=layout_seed)
    elif (prepared.task, prepared.seeds, prepared.init, prepared.layout_seed) != (
        task,
        seeds,
        init,
        layout_seed,
    ):
        raise InputError("prepared was built for another task, seeds, init or layout")
    elif prepared.m < m:
        raise InputError(f"prepared holds {prepared.m} trajectories per seed, fewer than m = {m}")
    base = prepared.base
    # pad every buffer to the stream length, masked: one compile serves every m <= it
    mask = jnp.broadcast_to(jnp.arange(prepared.m) < m, prepared.returns.shape)
    buf = Buffer(prepared.counts_u, prepared.returns, mask)

    masks = _split_masks(prepared.m, m)
    runs = [(i, fold) for i, mt in enumerate(methods) for fold in _FOLDS[mt.split]]
    logp_all = _train_runs(prepared, buf, masks, methods, runs, checkpoints)
    cells = []
    for lp in logp_all:
        per_run = _evaluate_runs(prepared, buf, masks, jnp.asarray(lp), [f[1] for _, f in runs])
        per_method = _per_method(per_run, [i for i, _ in runs], len(methods))
        is_wis = np.array([mt.estimator == "wis" for mt in methods])[:, None]
        j_is, j_wis = per_method["j_is"], per_method["j_wis"]
        cells.append(
            CellResult(
                task=task,
                m=m,
                seeds=seeds,
                methods=methods,
                delta=delta,
                j=per_method["j"],
                j_hat=np.where(is_wis, j_wis, j_is),
                j_hat_is=j_is,
                j_hat_wis=j_wis,
                p_goal=per_method["p_goal"],
                eps1=per_method["eps1"],
                eps2=per_method["eps2"],
                ess=per_method["ess"],
                j_behavior=np.asarray(base.expected_return, np.float64),
                buffer_return=np.asarray(prepared.returns[:, :m].mean(axis=-1), np.float64),
            )
        )
    return cells if checkpoints is not None else cells[0]


def _groups(methods, runs) -> list[_Group]:
    """The runs grouped by (family, estimator, training data), in order of appearance."""
    groups: dict[tuple[str, str, str], _Group] = {}
    for r, (i, (train, _)) in enumerate(runs):
        key = (methods[i].family, methods[i].estimator, train)
        groups.setdefault(key, _Group(*key, [])).runs.append(r)
    return list(groups.values())


def _train_runs(prepared, buf, masks, methods, runs, checkpoints) -> np.ndarray:
    """Train every run on every seed; log pi per (checkpoint, run, seed, image, action)."""
    n_stops = 1 if checkpoints is None else len(checkpoints)
    shape = (n_stops, len(runs), len(prepared.seeds), *prepared.logp_hat_u.shape[1:])
    logp_all = np.zeros(shape, np.float32)
    for g in _groups(methods, runs):
        mts = [methods[runs[r][0]] for r in g.runs]
        coefs = jnp.asarray([mt.coef for mt in mts], jnp.float32)
        lrs = jnp.asarray([mt.lr for mt in mts], jnp.float32)
        k = len(mts)
        # broadcast seeds' data over the runs of the group: leading axes (k, N)
        params = jax.tree.map(lambda x, k=k: jnp.broadcast_to(x, (k, *x.shape)), prepared.params0)
        opt_state = adam_init(params)
        logp_ref_u = jnp.broadcast_to(prepared.logp_hat_u, (k, *prepared.logp_hat_u.shape))
        if checkpoints is None:
            limits = jnp.asarray([mt.steps for mt in mts], jnp.int32)
            group_stops = [max(mt.steps for mt in mts)]
        else:
            limits = jnp.full(k, checkpoints[-1], jnp.int32)
            group_stops = checkpoints
        train_buf = (
            buf
            if g.train == "all"
            else buf._replace(mask=jnp.broadcast_to(masks[g.train], buf.mask.shape))
        )
        done = 0
        for c, stop in enumerate(group_stops):
            # step counter t restarts per segment: shift the limits by what is done
            params, opt_state, logp_ref_u, logp = train_batch(
                prepared.net,
                g.family,
                g.estimator,
                stop - done,
                params,
                opt_state,
                logp_ref_u,
                done == 0,
                train_buf,
                prepared.tables.images,
                coefs,
                lrs,
                limits - done,
            )
            done = stop
            logp_all[c, g.runs] = np.asarray(logp)
    return logp_all


def _evaluate_runs(prepared, buf, masks, logp, judged_on) -> dict[str, np.ndarray]:
    """Exact figures of every run, and its estimates on the data that judges it."""
    tables = prepared.tables
    ev = _exact(tables.mdp, tables.image_of_state, logp, prepared.pi_hat)
    out = {
        "j": np.asarray(ev.expected_return, np.float64),
        "p_goal": np.asarray(ev.goal_probability, np.float64),
        "eps1": np.asarray(ev.trajectory_kl, np.float64),
    }
    keys = ("j_is", "j_wis", "eps2", "ess")
    if set(judged_on) == {"all"}:  # every run judged on its own buffer: one batch
        for name, v in zip(keys, _buffer_metrics(logp, prepared.logp_hat_u, buf)):
            out[name] = np.asarray(v, np.float64)
        return out
    for name in keys:
        out[name] = np.zeros(out["j"].shape)
    for key in dict.fromkeys(judged_on):
        idx = [r for r, k in enumerate(judged_on) if k == key]
        judge = buf._replace(mask=jnp.broadcast_to(masks[key], buf.mask.shape))
        for name, v in zip(
            keys, _buffer_metrics(logp[np.asarray(idx)], prepared.logp_hat_u, judge)
        ):
            out[name][idx] = np.asarray(v, np.float64)
    return out


def _per_method(per_run: dict[str, np.ndarray], method_of_run, n_methods) -> dict:
    """Each method's figures: its one run's, or the mean over its runs (cross-fitting)."""
    method_of_run = np.asarray(method_of_run)
    out = {}
    for name, v in per_run.items():
        rows = []
        for i in range(n_methods):
            mine = np.flatnonzero(method_of_run == i)
            rows.append(v[mine[0]] if len(mine) == 1 else v[mine].mean(axis=0))
        out[name] = np.stack(rows)
    return out


@partial(jax.jit, static_argnames="mdp")
def _exact(mdp, image_of_state, logp_u, pi_hat):
    """Exact J, P(goal), eps1 of trained policies ``logp_u`` (M, N, U, A)."""
    pi = jnp.exp(logp_u)[:, :, image_of_state]  # (M, N, S, A)
    return exact_evaluation(mdp, pi, pi_hat[None])


@jax.jit
def _buffer_metrics(logp_u, logp_hat_u, buf: Buffer):
    """IS and WIS estimates, eps2 = L(pi, B) and the ESS of each (method, seed) on its buffer."""
    per_run = jax.vmap(jax.vmap(log_weights), in_axes=(None, 0, None))
    log_w = per_run(buf.counts_u, logp_u, logp_hat_u)  # (M, N, m_stream)

    def one(lw, b):
        return (
            ordinary_is_from_weights(lw, b.returns, mask=b.mask),
            weighted_is_from_weights(lw, b.returns, mask=b.mask),
            biris_penalty_from_weights(lw, mask=b.mask),
        )

    j_is, j_wis, eps2 = jax.vmap(jax.vmap(one), in_axes=(0, None))(log_w, buf)
    lse = jax.scipy.special.logsumexp
    masked = jnp.where(buf.mask[None], log_w, -jnp.inf)
    ess = jnp.exp(2 * lse(masked, axis=-1) - lse(2 * masked, axis=-1))
    return j_is, j_wis, eps2, ess
