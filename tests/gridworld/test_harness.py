"""The MiniGrid PG harness: determinism, paired design, identities and bad input."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biris.gridworld import build_mdp
from biris.gridworld.cell import Method, paper_methods
from biris.gridworld.harness import _tables, run_cell
from biris.gridworld.policy import PatchConv2x2, _max_pool_2x2, init_params, make_policy
from biris.gridworld.training import log_weights
from biris.ope import trajectory_log_weights

# its module fixtures are built once: every test of the file on one xdist worker
pytestmark = pytest.mark.xdist_group("harness")

TASK = "MiniGrid-Empty-5x5-v0"


@pytest.fixture(scope="module")
def cell():
    return run_cell(TASK, 8, [0, 1, 2, 3], paper_methods())


def test_same_seed_same_numbers(cell):
    again = run_cell(TASK, 8, [0, 1, 2, 3], paper_methods())
    np.testing.assert_array_equal(cell.j, again.j)
    np.testing.assert_array_equal(cell.j_hat, again.j_hat)


def test_seed_alone_equals_seed_in_batch_and_seeds_differ(cell):
    alone = run_cell(TASK, 8, [2], paper_methods())
    np.testing.assert_allclose(alone.j[:, 0], cell.j[:, 2], rtol=1e-5)
    np.testing.assert_allclose(alone.j_hat[:, 0], cell.j_hat[:, 2], rtol=1e-4)
    assert len(np.unique(cell.j_behavior)) == 4
    assert len(np.unique(cell.buffer_return)) == 4


def test_zero_steps_is_the_behaviour_policy():
    methods = [Method("IS0", "is", 0.0, 1e-4, 0), Method("WIS0", "wis", 0.3, 1e-4, 0)]
    c = run_cell(TASK, 6, [5, 6], methods)
    np.testing.assert_allclose(c.j, np.broadcast_to(c.j_behavior, c.j.shape), rtol=1e-5)
    # ratios are all 1: both estimators give the buffer's mean return, eps1 = eps2 = 0
    np.testing.assert_allclose(c.j_hat, np.broadcast_to(c.buffer_return, c.j.shape), rtol=1e-5)
    assert np.all(np.abs(c.eps1) < 1e-6) and np.all(c.eps2 < 1e-6)
    np.testing.assert_allclose(c.ess, 6.0, rtol=1e-5)


def test_training_improves_j_hat_and_biris_keeps_policy_closer(cell):
    i_is, i_biris = cell.method_index("PG+IS"), cell.method_index("PG+IS+BIRIS")
    assert np.all(cell.j_hat_is[i_is] > cell.buffer_return)  # it optimised J_hat
    assert cell.eps2[i_biris].mean() < cell.eps2[i_is].mean()
    assert np.all(np.isfinite(cell.bound)) and cell.bound_held.dtype == bool
    big = run_cell(TASK, 8, [0, 1], [Method("huge", "is", 1e4, 1e-4, 20)])
    assert np.all(np.abs(big.improvement) < np.abs(cell.improvement[i_is, :2]))


def test_fewer_steps_in_one_batch_equal_a_separate_run():
    mixed = run_cell(
        TASK, 6, [1], [Method("a", "is", 0.0, 1e-4, 5), Method("b", "is", 0.0, 1e-4, 20)]
    )
    alone = run_cell(TASK, 6, [1], [Method("a", "is", 0.0, 1e-4, 5)])
    np.testing.assert_allclose(mixed.j[0], alone.j[0], rtol=1e-5)
    ckpt = run_cell(TASK, 6, [1], [Method("b", "is", 0.0, 1e-4, 99)], checkpoints=[5, 20])
    np.testing.assert_allclose(ckpt[0].j[0], alone.j[0], rtol=1e-5)
    np.testing.assert_allclose(ckpt[1].j[0], mixed.j[1], rtol=1e-5)


@pytest.fixture(scope="module")
def first_steps():
    """IS and WIS with alpha 0 and 3, evaluated after 1 and 2 steps (one compiled step);
    and alpha 3 trained for 2 steps straight."""

    def run(alpha, **kw):
        methods = [Method("is", "is", alpha, 1e-4, 2), Method("wis", "wis", alpha, 1e-4, 2)]
        return run_cell(TASK, 6, [1, 2], methods, **kw)

    return run(0.0, checkpoints=[1, 2]), run(3.0, checkpoints=[1, 2]), run(3.0)


def test_first_biris_gradient_is_exactly_zero_at_pi_hat(first_steps):
    # At step 0 pi == pi_hat: the log-weights are exactly 0 and the penalty's gradient
    # (the subgradient 0 of |1 - w| at w = 1) adds exactly nothing, so one step with BIRIS
    # is one step without it, bit for bit (the same program: alpha is an input). From the
    # second step on the penalty acts.
    without, with_biris, _ = first_steps
    np.testing.assert_array_equal(with_biris[0].j, without[0].j)
    assert not np.any(with_biris[1].j == without[1].j)


def test_biris_reference_carries_across_checkpoint_segments(first_steps):
    # the reference log pi_hat is set at step 0 only: a later segment does not reset it
    _, segments, straight = first_steps
    np.testing.assert_allclose(segments[1].j, straight.j, rtol=1e-5)
    np.testing.assert_allclose(segments[1].eps2, straight.eps2, rtol=1e-4)


def test_counts_log_weights_equal_per_steplog_weights():
    """Sufficient statistics over distinct images == a pass over every stored step."""
    mdp = build_mdp("MiniGrid-Empty-Random-6x6-v0")
    tables = _tables(mdp)
    rng = np.random.default_rng(0)
    u = tables.images.shape[0]
    logp = jax.nn.log_softmax(jnp.asarray(rng.normal(size=(u, 7)), jnp.float32))
    logp_hat = jax.nn.log_softmax(jnp.asarray(rng.normal(size=(u, 7)), jnp.float32))
    counts = rng.integers(0, 3, size=(4, mdp.n_states, 7)).astype(np.float32)
    counts_u = np.einsum("msa,su->mua", counts, np.asarray(tables.state_to_image))
    ours = np.asarray(log_weights(jnp.asarray(counts_u), logp, logp_hat))
    image = np.asarray(tables.image_of_state)
    steps = [
        [(s, a) for s in range(mdp.n_states) for a in range(7) for _ in range(int(counts[i, s, a]))]
        for i in range(4)
    ]
    horizon = max(len(x) for x in steps)
    t = np.zeros((4, horizon))
    b = np.zeros((4, horizon))
    for i, seq in enumerate(steps):
        for k, (s, a) in enumerate(seq):
            t[i, k], b[i, k] = logp[image[s], a], logp_hat[image[s], a]
    ref = trajectory_log_weights(t, b, lengths=[len(x) for x in steps])
    np.testing.assert_allclose(ours, np.asarray(ref), rtol=1e-4, atol=1e-3)


def test_images_are_deduplicated_without_loss():
    mdp = build_mdp("MiniGrid-Empty-16x16-v0")
    tables = _tables(mdp)
    np.testing.assert_array_equal(
        np.asarray(tables.images)[np.asarray(tables.image_of_state)], mdp.obs
    )
    assert tables.images.shape[0] < mdp.n_states


def test_patch_conv_and_pool_equal_flax_layers():
    x = jax.random.normal(jax.random.key(0), (5, 7, 7, 3))
    pc = PatchConv2x2(16)
    p = pc.init(jax.random.key(1), x)
    ref = nn.Conv(16, (2, 2), padding="VALID").apply(p, x)
    np.testing.assert_allclose(pc.apply(p, x), ref, rtol=1e-5, atol=1e-5)
    y = jax.random.normal(jax.random.key(2), (5, 6, 6, 16))
    np.testing.assert_array_equal(_max_pool_2x2(y), nn.max_pool(y, (2, 2), strides=(2, 2)))


def test_torch_and_flax_init():
    torch_params = init_params(make_policy("torch"), [0, 1])
    flat = jax.tree_util.tree_flatten_with_path(torch_params)[0]
    for path, leaf in flat:
        layer = path[-2].key
        kernel = [v for p, v in flat if p[-2].key == layer and p[-1].key == "kernel"][0]
        bound = 1 / np.sqrt(np.prod(kernel.shape[1:-1]))  # leading axis: the seed
        assert np.abs(leaf).max() <= bound and np.abs(leaf).max() > 0.5 * bound
    assert not np.array_equal(flat[0][1][0], flat[0][1][1])  # seeds differ
    flax_params = init_params(make_policy("flax"), [0])
    for path, leaf in jax.tree_util.tree_flatten_with_path(flax_params)[0]:
        if path[-1].key == "bias":
            assert np.all(leaf == 0)
    # same seed, same network, alone or in a batch
    np.testing.assert_array_equal(
        jax.tree.leaves(init_params(make_policy("torch"), [1]))[0][0], flat[0][1][1]
    )


def test_env_sampler_path_runs():
    c = run_cell(TASK, 2, [0], paper_methods(), sampler="env")
    assert c.j.shape == (4, 1) and np.all(np.isfinite(c.j))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(task="MiniGrid-Nope-v0"), "Supported task ids"),
        (dict(m=1), "m must be an integer >= 2"),
        (dict(seeds=[]), "at least one seed"),
        (dict(seeds=[-1]), "seed must be an integer >= 0"),
        (dict(init="kaiming"), "init must be one of"),
        (dict(sampler="mc"), "sampler must be one of"),
        (dict(delta=1.0), "delta must be in"),
    ],
)
def test_bad_input(kwargs, match):
    args = dict(task=TASK, m=4, seeds=[0], methods=paper_methods())
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        run_cell(args.pop("task"), args.pop("m"), args.pop("seeds"), args.pop("methods"), **args)


def test_method_bad_input():
    with pytest.raises(ValueError, match="alpha must be in"):
        Method("x", "is", -0.1)
    with pytest.raises(ValueError, match="estimator must be one of"):
        Method("x", "dr")
    with pytest.raises(ValueError, match="alpha must be in"):
        paper_methods(alpha=-1)


def test_buffers_are_prefixes_so_a_cell_alone_equals_it_in_a_grid():
    from biris.gridworld.harness import prepare_cell

    seeds = (0, 1)
    prepared = prepare_cell(TASK, seeds, 60)  # two sampling chunks
    alone = run_cell(TASK, 6, seeds, paper_methods())
    shared = run_cell(TASK, 6, seeds, paper_methods(), prepared=prepared)
    # the same buffers exactly (integer visit counts) ...
    np.testing.assert_array_equal(alone.buffer_return, shared.buffer_return)
    # ... and the same numbers up to float32 rounding: a grid masks a longer stream, and
    # XLA may order the reductions of another shape differently on another CPU
    np.testing.assert_allclose(alone.j_hat, shared.j_hat, rtol=1e-5)
    np.testing.assert_allclose(alone.j, shared.j, rtol=1e-5)
    small = prepare_cell(TASK, seeds, 6)
    assert small.m == 50 and prepared.m == 100
    np.testing.assert_array_equal(small.counts_u, prepared.counts_u[:, :50])
    assert not np.array_equal(prepared.counts_u[:, 50:56], prepared.counts_u[:, :6])
    with pytest.raises(ValueError, match="fewer than m"):
        run_cell(TASK, 60, seeds, paper_methods(), prepared=small)
