"""Enumerate a MiniGrid task as an explicit deterministic MDP over (cell, dir).

The tables are built by driving the *real* environment: for every state the agent's
position and direction are set on the unwrapped env and every action is stepped. The
builder refuses (``ValueError`` with the reason) any task for which (cell, dir) is not a
sufficient, fixed state: a layout that changes between resets, steps that change the
grid or use randomness, objects the agent can carry, rewards of another form, or too
many states.

The initial-state distribution is EmptyEnv's reset logic, modelled exactly (a fixed start,
or a uniform start over the empty cells and directions); for any other env class it is
the start that the real env's seeded resets all give, and a start that changes between
resets is refused. With ``fixed_seed`` the layout and start are those of one seed.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from biris.errors import InputError
from biris.published import PAPER_TABLE1_TASKS

__all__ = [
    "SUPPORTED_TASKS",
    "GridMDP",
    "build_mdp",
    "goal_reward",
]

SUPPORTED_TASKS: tuple[str, ...] = PAPER_TABLE1_TASKS
"""The six Empty tasks of Table 1, checked transition by transition against the real env."""

# Number of extra seeded resets compared with ``reset(seed=seed)``: the grid layout, and
# (for env classes whose reset logic is not modelled) the start, must be the same in all
# of them. Assumed: a layout or start that is the same over these 1 + 32 seeded resets is
# fixed. A uniform random choice among n >= 2 layouts or starts passes unnoticed with
# probability n**-32 <= 2.4e-10; a choice that is almost never made (or that no seed in
# seed ... seed + 32 makes) can pass.
_RESET_CHECK_SEEDS = 32

# How a refused task can still be built: on the one layout and start of one seed.
_USE_A_FIXED_LAYOUT = (
    "use a fixed layout, the one of reset(seed=N) that every episode then uses: "
    "layout_seed=N in Python or a sweep file (build_mdp(task, seed=N, fixed_seed=True)), "
    "--layout-seed N on the command line"
)


def goal_reward(t, max_steps: int):
    """Reward of entering the goal with the action taken at 0-based step index ``t``.

    MiniGrid pays ``1 - 0.9 * step_count / max_steps`` where ``step_count = t + 1`` is the
    count after the move.

    Args:
      t: the step index: a Python number, a numpy or a JAX array.
      max_steps: the task's step limit.

    Returns:
      The reward, shaped as ``t``.
    """
    return 1.0 - 0.9 * (t + 1) / max_steps


@dataclass(frozen=True, eq=False)
class GridMDP:
    """A MiniGrid task as a deterministic finite-horizon MDP.

    States are the non-terminal (cell, dir) pairs reachable from the initial-state
    distribution, ordered lexicographically by (x, y, dir). Index ``n_states`` is the
    terminal sentinel: every transition that terminates the episode (entering the goal,
    or lava for tasks that have it) goes there. The episode is truncated after
    ``max_steps`` steps.

    Equality and hashing are by identity, so an instance can be a static argument of
    ``jax.jit``; ``build_mdp`` caches instances, so the same task gives the same object.
    """

    task_id: str
    seed: int
    max_steps: int
    n_states: int
    n_actions: int
    cells_dirs: np.ndarray  # (S, 3) int64: x, y, dir
    obs: np.ndarray  # (S, 7, 7, 3) uint8: the env's ``image`` observation
    next_state: np.ndarray  # (S, A) int32, n_states = terminal
    enters_goal: np.ndarray  # (S, A) bool
    init_dist: np.ndarray  # (S,) float64
    grid: np.ndarray  # (W, H, 3) uint8: ``env.grid.encode()`` of the fixed layout
    fixed_seed: bool = False  # True: the layout is the one of ``reset(seed=seed)`` only

    @property
    def terminal(self) -> int:
        """Index of the terminal sentinel state (``n_states``)."""
        return self.n_states

    def goal_reward(self, t):
        """Reward of entering the goal at 0-based step index ``t`` (``goal_reward`` of this task).

        Args:
          t: the step index (a number or an array).

        Returns:
          ``1 - 0.9 (t + 1) / max_steps``, shaped as ``t``.
        """
        return goal_reward(t, self.max_steps)

    @functools.cached_property
    def state_index(self) -> dict[tuple[int, int, int], int]:
        """Map ``(x, y, dir) -> state index``."""
        return {(int(x), int(y), int(d)): i for i, (x, y, d) in enumerate(self.cells_dirs)}

    @functools.cached_property
    def inflow(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Incoming transitions of every state, grouped by source: ``(src, members, mask)``.

        For state ``s'`` and slot ``k``, ``src[s', k]`` is a source state ``s`` and
        ``members[s', k, :]`` (where ``mask``) are the flat indices ``s * A + a`` of the
        actions with ``next_state[s, a] == s'``. Shapes (S, K) and (S, K, M); padding
        points at index 0 with ``mask`` False. With ``W[s', k] = sum_m pi_flat[members]``
        a state distribution propagates by a gather: ``d'[s'] = sum_k W[s', k] d[src]``.
        """
        s_n, a_n = self.n_states, self.n_actions
        src_all = np.repeat(np.arange(s_n), a_n)
        dest_all = self.next_state.reshape(-1).astype(np.int64)
        keep = dest_all < s_n
        flat = np.flatnonzero(keep)
        pair = dest_all[keep] * s_n + src_all[keep]
        pairs, pair_id = np.unique(pair, return_inverse=True)
        p_dest, p_src = pairs // s_n, pairs % s_n
        indeg = np.bincount(p_dest, minlength=s_n)
        k = max(int(indeg.max(initial=0)), 1)
        p_slot = np.arange(pairs.size) - np.concatenate([[0], np.cumsum(indeg)[:-1]])[p_dest]
        mult = np.bincount(pair_id, minlength=pairs.size)
        m = max(int(mult.max(initial=0)), 1)
        order = np.argsort(pair_id, kind="stable")
        pid_sorted = pair_id[order]
        m_slot = np.arange(order.size) - np.concatenate([[0], np.cumsum(mult)[:-1]])[pid_sorted]
        src = np.zeros((s_n, k), dtype=np.int32)
        members = np.zeros((s_n, k, m), dtype=np.int32)
        mask = np.zeros((s_n, k, m), dtype=bool)
        src[p_dest, p_slot] = p_src
        members[p_dest[pid_sorted], p_slot[pid_sorted], m_slot] = flat[order]
        mask[p_dest[pid_sorted], p_slot[pid_sorted], m_slot] = True
        return src, members, mask

    def state_of(self, x: int, y: int, d: int) -> int:
        """Index of the state with the agent at cell (x, y) facing ``d``.

        Args:
          x: the column.
          y: the row.
          d: the direction (0 east, 1 south, 2 west, 3 north).

        Returns:
          The state's index.

        Raises:
          KeyError: when that is not a state of the task.
        """
        try:
            return self.state_index[(int(x), int(y), int(d))]
        except KeyError:
            raise KeyError(f"({x}, {y}, dir {d}) is not a state of {self.task_id}") from None


# ----------------------------------------------------------------------------------------
# Builder
# ----------------------------------------------------------------------------------------


def _registered_minigrid_ids() -> list[str]:
    import gymnasium as gym
    import minigrid  # noqa: F401  (registers the MiniGrid envs)

    return sorted(k for k in gym.registry if k.startswith("MiniGrid-"))


def _unknown(task_id: str, why: str) -> InputError:
    return InputError(
        f"{why}: {task_id!r}. Supported task ids: {', '.join(SUPPORTED_TASKS)} "
        "(other deterministic MiniGrid tasks with a fixed grid and start may also be built)."
    )


def _make_unwrapped(task_id: str):
    import gymnasium as gym
    import minigrid  # noqa: F401
    from minigrid.minigrid_env import MiniGridEnv

    if task_id not in gym.registry:
        raise _unknown(task_id, "unknown task id")
    env = gym.make(task_id)
    u = env.unwrapped
    if not isinstance(u, MiniGridEnv):
        env.close()
        raise _unknown(task_id, "not a MiniGrid task")
    return env, u


def _set_state(u, x: int, y: int, d: int) -> None:
    u.agent_pos = (int(x), int(y))
    u.agent_dir = int(d)
    u.carrying = None


def _grid_state(grid) -> list:
    """Cheap exact fingerprint of the grid: each cell's object (by identity) and encoding."""
    return [None if o is None else (o, o.encode()) for o in grid.grid]


def _agent_state(u) -> tuple[int, int, int]:
    return int(u.agent_pos[0]), int(u.agent_pos[1]), int(u.agent_dir)


def _init_support(
    u, task_id: str, fixed_seed: bool, starts: set[tuple[int, int, int]]
) -> dict[tuple[int, int, int], float]:
    """Initial-state distribution: EmptyEnv's reset logic exactly, else the one start
    that every reset of the layout check gave (``starts``)."""
    from minigrid.envs.empty import EmptyEnv

    start = _agent_state(u)
    if fixed_seed:
        return {start: 1.0}
    if type(u) is EmptyEnv:
        if u.agent_start_pos is not None:
            x, y = u.agent_start_pos
            return {(int(x), int(y), int(u.agent_start_dir)): 1.0}
        # ``place_agent``: rejection sampling of a uniform cell until it is empty
        # (``grid.get(x, y) is None``), then a uniform direction.
        cells = [
            (x, y)
            for x in range(u.grid.width)
            for y in range(u.grid.height)
            if u.grid.get(x, y) is None
        ]
        p = 1.0 / (4 * len(cells))
        return {(x, y, d): p for (x, y) in cells for d in range(4)}
    if starts == {start}:  # the same start in every seeded reset: taken as fixed
        return {start: 1.0}
    raise InputError(
        f"cannot enumerate {task_id}: its start changes between resets "
        f"({len(starts)} starts over {_RESET_CHECK_SEEDS + 1} seeds) and the start "
        f"distribution of {type(u).__name__} is not known to biris (only EmptyEnv's is "
        f"modelled); {_USE_A_FIXED_LAYOUT}"
    )


def _build(task_id: str, seed: int, fixed_seed: bool, max_states: int) -> GridMDP:
    env, u = _make_unwrapped(task_id)
    try:
        return _enumerate(env, u, task_id, seed, fixed_seed, max_states)
    finally:
        env.close()


def _enumerate(env, u, task_id, seed, fixed_seed, max_states) -> GridMDP:
    n_actions = int(u.action_space.n)
    max_steps = int(u.max_steps)
    starts = _check_layout(u, task_id, seed, fixed_seed)
    u.reset(seed=seed)
    grid0 = u.grid.encode()
    if u.carrying is not None:
        raise InputError(f"cannot enumerate {task_id}: the agent starts carrying an object")

    init = _init_support(u, task_id, fixed_seed, starts)
    start = _agent_state(u)
    if start not in init:
        raise InputError(
            f"cannot enumerate {task_id}: reset(seed={seed}) starts at {start}, outside the "
            "initial-state support derived from the env's reset logic"
        )
    saved_rng = u._np_random
    try:
        trans, step_obs = _explore(u, task_id, init, n_actions, max_steps, max_states)
    finally:
        u._np_random = saved_rng
    arrays = _tables(u, task_id, trans, step_obs, init, n_actions)
    arrays["grid"] = grid0
    for arr in arrays.values():
        arr.setflags(write=False)
    return GridMDP(
        task_id=task_id,
        seed=int(seed),
        max_steps=max_steps,
        n_states=len(trans),
        n_actions=n_actions,
        fixed_seed=bool(fixed_seed),
        **arrays,
    )


def _check_layout(u, task_id, seed, fixed_seed) -> set[tuple[int, int, int]]:
    """The layout must not depend on the reset seed (unless the caller fixes the seed);
    the starts of the same resets are the evidence for a fixed start (returned)."""
    starts: set[tuple[int, int, int]] = set()
    if fixed_seed:
        return starts
    u.reset(seed=seed)
    grid0 = u.grid.encode()
    starts.add(_agent_state(u))
    for k in range(1, _RESET_CHECK_SEEDS + 1):
        u.reset(seed=seed + k)
        if not np.array_equal(u.grid.encode(), grid0):
            raise InputError(
                f"cannot enumerate {task_id}: its grid layout changes between resets "
                f"(seed {seed} vs {seed + k}), so (cell, dir) of one fixed grid is not "
                f"the state; {_USE_A_FIXED_LAYOUT}"
            )
        starts.add(_agent_state(u))
    return starts


def _explore(u, task_id, init, n_actions, max_steps, max_states):
    """Breadth-first enumeration of the states reachable from the initial support: each
    state's row of ``(next state or None, entered the goal)`` per action, and the
    observation each state is entered with."""
    grid0_state = _grid_state(u.grid)
    goal_r = float(goal_reward(0, max_steps))
    rngs = (np.random.default_rng(12345), np.random.default_rng(54321))
    trans: dict[tuple[int, int, int], list[tuple[tuple[int, int, int] | None, bool]]] = {}
    step_obs: dict[tuple[int, int, int], np.ndarray] = {}
    frontier = sorted(init)
    seen = set(frontier)
    while frontier:
        new = []
        for state in frontier:
            row = []
            for a in range(n_actions):
                nxt, r, term, img = _checked_step(u, task_id, state, a, grid0_state, rngs)
                if term:
                    row.append((None, _is_goal(task_id, r, goal_r)))
                    continue
                if r != 0.0:
                    raise InputError(
                        f"cannot enumerate {task_id}: non-terminal reward {r} in state "
                        f"{state}, action {a} (only a goal reward is supported)"
                    )
                row.append((nxt, False))
                prev = step_obs.get(nxt)
                if prev is None:
                    step_obs[nxt] = img
                elif not np.array_equal(prev, img):
                    raise InputError(
                        f"cannot enumerate {task_id}: the observation of {nxt} depends "
                        "on how it was reached"
                    )
                if nxt not in seen:
                    seen.add(nxt)
                    new.append(nxt)
                    if len(seen) > max_states:
                        raise InputError(
                            f"cannot enumerate {task_id}: more than max_states="
                            f"{max_states} reachable (cell, dir) states"
                        )
            trans[state] = row
        frontier = new
    return trans, step_obs


def _step(u, state, a, rng):
    """One step of the env from ``state``, its randomness from ``rng``."""
    _set_state(u, *state)
    u.step_count = 0
    u._np_random = rng  # the step must not depend on the env's random stream
    obs, r, term, trunc, _ = u.step(a)
    return _agent_state(u), float(r), bool(term), obs["image"], u.carrying


def _checked_step(u, task_id, state, a, grid0_state, rngs):
    """``_step``, refused where (cell, dir) is not a sufficient, deterministic state."""
    nxt, r, term, img, carrying = _step(u, state, a, rngs[0])
    if carrying is not None:
        raise InputError(
            f"cannot enumerate {task_id}: action {a} in state {state} picks "
            "up an object, so (cell, dir) is not a sufficient state"
        )
    if _grid_state(u.grid) != grid0_state:
        raise InputError(
            f"cannot enumerate {task_id}: action {a} in state {state} "
            "changes the grid (objects, doors, keys or moving obstacles), "
            "so (cell, dir) is not a sufficient state"
        )
    again = _step(u, state, a, rngs[1])
    if again[:3] != (nxt, r, term) or not np.array_equal(again[3], img):
        raise InputError(
            f"cannot enumerate {task_id}: action {a} in state {state} is "
            "stochastic (two steps with different random streams differ)"
        )
    return nxt, r, term, img


def _is_goal(task_id, r, goal_r) -> bool:
    """Whether a terminal step with reward ``r`` entered the goal (else e.g. lava)."""
    if r == 0.0:
        return False  # e.g. lava: terminal, no reward
    if np.isclose(r, goal_r, rtol=0, atol=1e-12):
        return True
    raise InputError(
        f"cannot enumerate {task_id}: terminal reward {r} is not 1 - 0.9 * step_count / max_steps"
    )


def _tables(u, task_id, trans, step_obs, init, n_actions) -> dict[str, np.ndarray]:
    """Index the states (sorted) and fill the MDP's tables."""
    states = sorted(trans)
    index = {s: i for i, s in enumerate(states)}
    n = len(states)
    next_state = np.empty((n, n_actions), dtype=np.int32)
    enters_goal = np.zeros((n, n_actions), dtype=bool)
    for s, row in trans.items():
        i = index[s]
        for a, (nxt, goal) in enumerate(row):
            next_state[i, a] = n if nxt is None else index[nxt]
            enters_goal[i, a] = goal
    obs = np.empty((n, *u.observation_space["image"].shape), dtype=np.uint8)
    for i, s in enumerate(states):
        _set_state(u, *s)
        obs[i] = u.gen_obs()["image"]
        if s in step_obs and not np.array_equal(step_obs[s], obs[i]):
            raise InputError(f"cannot enumerate {task_id}: observation of {s} is not unique")
    init_dist = np.zeros(n, dtype=np.float64)
    for s, p in init.items():
        if s not in index:  # pragma: no cover - init states are enumerated first
            raise AssertionError(s)
        init_dist[index[s]] = p
    init_dist /= init_dist.sum()
    return dict(
        cells_dirs=np.asarray(states, dtype=np.int64).reshape(n, 3),
        obs=obs,
        next_state=next_state,
        enters_goal=enters_goal,
        init_dist=init_dist,
    )


@functools.cache
def _build_cached(task_id: str, seed: int, fixed_seed: bool, max_states: int) -> GridMDP:
    return _build(task_id, seed, fixed_seed, max_states)


def build_mdp(
    task_id: str,
    seed: int = 0,
    *,
    fixed_seed: bool = False,
    max_states: int = 50_000,
) -> GridMDP:
    """Build (and cache) the explicit MDP of a MiniGrid task by driving the real env.

    Args:
      task_id: a gymnasium id; ``SUPPORTED_TASKS`` are checked against the env in the test
        suite, other deterministic MiniGrid tasks with a fixed grid and a fixed start (e.g.
        DistShift1) also work. The start of EmptyEnv's random-start tasks is modelled
        (uniform); any other start that changes between resets is refused.
      seed: the seed of the ``reset`` used to read the layout.
      fixed_seed: build the MDP of the single layout and start state that
        ``reset(seed=seed)`` generates (for tasks such as FourRooms whose layout or start is
        random). Every episode of the real env must then be reset with this seed.
      max_states: refuse tasks with more reachable (cell, dir) states.

    Returns:
      The ``GridMDP``: transition and reward tables, start distribution, state images.

    Raises:
      ValueError: unknown task id (the message lists the supported ids), or a task that
        cannot be enumerated (the message says why).
    """
    if not isinstance(task_id, str):
        raise _unknown(str(task_id), "task id must be a string")
    return _build_cached(task_id, int(seed), bool(fixed_seed), int(max_states))
