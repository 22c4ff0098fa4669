"""The enumerated tables: facts of the real minigrid package, errors, caching."""

from __future__ import annotations

import gymnasium as gym
import minigrid  # noqa: F401
import numpy as np
import pytest

from biris.gridworld import SUPPORTED_TASKS, GridMDP, build_mdp, goal_reward

# facts of the real minigrid package, checked by these tests
FACTS = {
    "MiniGrid-Empty-5x5-v0": (100, 32, (1, 1, 0)),
    "MiniGrid-Empty-Random-5x5-v0": (100, 32, None),
    "MiniGrid-Empty-6x6-v0": (144, 60, (1, 1, 0)),
    "MiniGrid-Empty-Random-6x6-v0": (144, 60, None),
    "MiniGrid-Empty-8x8-v0": (256, 140, (1, 1, 0)),
    "MiniGrid-Empty-16x16-v0": (1024, 780, (1, 1, 0)),
}


def test_supported_tasks():
    assert SUPPORTED_TASKS == tuple(FACTS)


@pytest.mark.parametrize("task", SUPPORTED_TASKS)
def test_facts(task):
    max_steps, n_states, start = FACTS[task]
    mdp = build_mdp(task)
    assert isinstance(mdp, GridMDP)
    assert mdp.task_id == task
    assert (mdp.max_steps, mdp.n_states, mdp.n_actions) == (max_steps, n_states, 7)
    assert mdp.cells_dirs.shape == (n_states, 3)
    assert mdp.obs.shape == (n_states, 7, 7, 3) and mdp.obs.dtype == np.uint8
    assert mdp.next_state.shape == (n_states, 7) and mdp.next_state.dtype == np.int32
    assert mdp.enters_goal.shape == (n_states, 7) and mdp.enters_goal.dtype == bool
    assert mdp.init_dist.shape == (n_states,) and mdp.init_dist.dtype == np.float64
    assert mdp.init_dist.sum() == pytest.approx(1.0, abs=1e-12)
    assert mdp.terminal == n_states
    assert ((mdp.next_state >= 0) & (mdp.next_state <= n_states)).all()
    # Terminal transitions are exactly the goal entries (no lava in Empty).
    np.testing.assert_array_equal(mdp.next_state == n_states, mdp.enters_goal)
    # States are unique (x, y, dir) and the goal cell (size-2, size-2) is not one.
    assert len({tuple(r) for r in mdp.cells_dirs}) == n_states
    size = mdp.grid.shape[0]
    assert not ((mdp.cells_dirs[:, 0] == size - 2) & (mdp.cells_dirs[:, 1] == size - 2)).any()
    # Only the two states next to the goal and facing it enter it (with forward).
    assert mdp.enters_goal.sum() == 2 and mdp.enters_goal[:, 2].sum() == 2
    if start is None:
        # Uniform over empty non-goal cells x 4 dirs: every state.
        np.testing.assert_allclose(mdp.init_dist, 1.0 / n_states)
    else:
        i = mdp.state_of(*start)
        assert mdp.init_dist[i] == 1.0
        assert mdp.init_dist.sum() == mdp.init_dist[i]


def test_image_aliasing_16x16():
    # The image aliases states: 780 states, 109 distinct images (220 distinct
    # (image, direction) pairs; "~220 distinct images" counts those pairs).
    mdp = build_mdp("MiniGrid-Empty-16x16-v0")
    assert len({o.tobytes() for o in mdp.obs}) == 109
    assert (
        len({(o.tobytes(), d) for o, d in zip(mdp.obs, mdp.cells_dirs[:, 2], strict=True)}) == 220
    )


def test_arrays_read_only_and_cached():
    mdp = build_mdp("MiniGrid-Empty-5x5-v0")
    assert build_mdp("MiniGrid-Empty-5x5-v0") is mdp
    with pytest.raises(ValueError):
        mdp.next_state[0, 0] = 0
    with pytest.raises(AttributeError):
        mdp.max_steps = 3  # frozen
    hash(mdp)  # usable as a static jit argument


def test_goal_reward():
    mdp = build_mdp("MiniGrid-Empty-5x5-v0")
    assert mdp.goal_reward(0) == pytest.approx(1 - 0.9 / 100)
    assert goal_reward(99, 100) == pytest.approx(0.1)
    np.testing.assert_allclose(mdp.goal_reward(np.arange(3)), 1 - 0.9 * np.arange(1, 4) / 100)


def test_state_of():
    mdp = build_mdp("MiniGrid-Empty-6x6-v0")
    for i, (x, y, d) in enumerate(mdp.cells_dirs):
        assert mdp.state_of(x, y, d) == i
    with pytest.raises(KeyError, match="not a state"):
        mdp.state_of(0, 0, 0)  # a wall


def test_inflow_tables_reconstruct_transitions():
    mdp = build_mdp("MiniGrid-Empty-8x8-v0")
    src, members, mask = mdp.inflow
    a_n = mdp.n_actions
    seen = np.zeros(mdp.n_states * a_n, dtype=int)
    for dest, k, j in zip(*np.nonzero(mask), strict=True):
        flat = members[dest, k, j]
        assert flat // a_n == src[dest, k]
        assert mdp.next_state[flat // a_n, flat % a_n] == dest
        seen[flat] += 1
    # Every non-terminal transition appears exactly once.
    np.testing.assert_array_equal(seen, (mdp.next_state < mdp.n_states).reshape(-1))


@pytest.mark.parametrize("bad", ["MiniGrid-Empty-7x7-v0", "Empty-5x5", "CartPole-v1", 3])
def test_unknown_task_lists_supported_ids(bad):
    with pytest.raises(ValueError) as err:
        build_mdp(bad)
    for task in SUPPORTED_TASKS:
        assert task in str(err.value)


@pytest.mark.parametrize("task", ["MiniGrid-DistShift1-v0", "MiniGrid-DistShift2-v0"])
def test_fixed_grid_and_start_builds_without_a_seed(task):
    # DistShift: fixed walls, lava strips and goal; start (1, 1) facing east.
    mdp = build_mdp(task)
    assert not mdp.fixed_seed
    assert mdp.init_dist[mdp.state_of(1, 1, 0)] == 1.0 and mdp.init_dist.sum() == 1.0
    terminal = mdp.next_state == mdp.n_states
    assert mdp.enters_goal.sum() == 2  # from the two cells next to the goal, facing it
    assert (terminal & ~mdp.enters_goal).sum() >= 1  # into lava


@pytest.mark.parametrize("task", ["MiniGrid-FourRooms-v0", "MiniGrid-LavaGapS5-v0"])
def test_random_layout_refused_unless_seed_fixed(task):
    # FourRooms: random walls, start and goal; LavaGapS5: a random gap in the lava.
    with pytest.raises(ValueError, match="layout changes between resets") as err:
        build_mdp(task)
    msg = str(err.value)
    assert "\n" not in msg
    for way in ("layout_seed=N", "fixed_seed=True", "--layout-seed N"):
        assert way in msg
    assert build_mdp(task, seed=1, fixed_seed=True).init_dist.max() == 1.0


@pytest.fixture
def random_start_task():
    """DistShift1's fixed grid with ``place_agent``'s random start (not modelled)."""
    task = "MiniGrid-DistShift1-RandomStart-test-v0"
    gym.register(task, entry_point="minigrid.envs:DistShiftEnv", kwargs={"agent_start_pos": None})
    yield task
    gym.registry.pop(task)


def test_random_start_refused_unless_seed_fixed(random_start_task):
    with pytest.raises(ValueError, match="start changes between resets") as err:
        build_mdp(random_start_task)
    msg = str(err.value)
    assert "\n" not in msg and "DistShiftEnv" in msg
    for way in ("layout_seed=N", "fixed_seed=True", "--layout-seed N"):
        assert way in msg
    mdp = build_mdp(random_start_task, seed=2, fixed_seed=True)
    env = gym.make(random_start_task)
    env.reset(seed=2)
    u = env.unwrapped
    assert mdp.init_dist[mdp.state_of(*u.agent_pos, u.agent_dir)] == 1.0
    env.close()


def test_carried_objects_refused():
    # DoorKey: the key can be picked up and the door opened; (cell, dir) is not enough.
    with pytest.raises(ValueError, match="not a sufficient state"):
        build_mdp("MiniGrid-DoorKey-5x5-v0", fixed_seed=True)


def test_moving_obstacles_refused():
    with pytest.raises(ValueError, match="changes the grid"):
        build_mdp("MiniGrid-Dynamic-Obstacles-5x5-v0", fixed_seed=True)


def test_too_many_states_refused():
    with pytest.raises(ValueError, match="max_states"):
        build_mdp("MiniGrid-Empty-8x8-v0", max_states=100)


def test_fixed_seed_lava_task():
    # LavaGap with a fixed seed: lava terminates without reward.
    mdp = build_mdp("MiniGrid-LavaGapS5-v0", seed=0, fixed_seed=True)
    assert mdp.fixed_seed and mdp.init_dist.max() == 1.0
    terminal = mdp.next_state == mdp.n_states
    assert mdp.enters_goal.sum() == 1
    assert (terminal & ~mdp.enters_goal).sum() >= 1  # into lava
