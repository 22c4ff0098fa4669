"""How much memory a run needs, checked against the machine's before anything is made.

``ExperimentConfig`` checks the counts of its tasks and evaluation curves when it is made
(``check_counts``); its replay buffers and networks need the task's sizes, so a run checks
them (``MemoryNeeds.check_memory``) once it knows its task, before allocating them.
"""

from __future__ import annotations

from biris._checks import check_fits, machine_memory
from biris.errors import InputError

ENV_BYTES = 2 * 2**20
"""Memory of one simulated task (a MuJoCo model and its data), about: a run keeps one per
seed for training and ``eval_episodes`` per seed for the test episodes."""
EVAL_BYTES = 200
"""Memory of one evaluation of one seed, about: its step and six curve values (numpy
rows and Python lists)."""


class MemoryNeeds:
    """The memory of a run's replay buffers and networks, as methods of ``ExperimentConfig``
    (they read its ``seeds``, ``replay``, ``buffer_size`` and ``hidden``)."""

    def replay_bytes(self, obs_dim: int, act_dim: int) -> int:
        """Memory of the replay buffers of every seed.

        float32 obs, next obs, action, reward, termination and behaviour log-density, with
        PER's sum and min trees.

        Args:
          obs_dim: the observation dimension.
          act_dim: the action dimension.

        Returns:
          The bytes.
        """
        per_row = 4 * (2 * obs_dim + act_dim + 3)
        total = self.buffer_size * per_row
        if self.replay == "per":
            total += 2 * 2 * (1 << max(0, (self.buffer_size - 1).bit_length())) * 8
        return self.seeds * total

    def network_bytes(self, obs_dim: int, act_dim: int) -> int:
        """Memory of the networks of every seed, about.

        The actor and two critics, each with its target copy and Adam's two moments, in
        float32 (the actor's two heads counted).

        Args:
          obs_dim: the observation dimension.
          act_dim: the action dimension.

        Returns:
          The bytes, an int.
        """

        def weights(sizes):
            return sum((a + 1) * b for a, b in zip(sizes[:-1], sizes[1:]))

        hidden = [int(h) for h in self.hidden]
        actor = weights([obs_dim, *hidden, 2 * act_dim])
        critic = weights([obs_dim + act_dim, *hidden, 1])
        return self.seeds * 4 * 4 * (actor + 2 * critic)

    def check_memory(self, obs_dim: int, act_dim: int) -> None:
        """Refuse replay buffers or networks larger than the memory of the machine that runs
        the job.

        They are allocated in one piece at the start, so this runs before any work.

        Args:
          obs_dim: the observation dimension.
          act_dim: the action dimension.
        """
        ram = machine_memory()
        if ram is None:  # no sysconf (Windows): not checked
            return
        need = self.replay_bytes(obs_dim, act_dim)
        if need > ram:
            fits = max(int(self.buffer_size * ram / need), 0)
            raise InputError(
                f"buffer_size {self.buffer_size} needs {need / 2**30:.1f} GiB for the replay "
                f"buffers ({self.seeds} seed(s) x {self.buffer_size} transitions of "
                f"{obs_dim} + {obs_dim} + {act_dim} + 3 float32), more than this machine's "
                f"{ram / 2**30:.1f} GiB; give a buffer_size <= {fits}"
            )
        need = self.network_bytes(obs_dim, act_dim)
        if need > ram:
            raise InputError(
                f"hidden {tuple(self.hidden)} needs {need / 2**30:.3g} GiB for the networks "
                f"({self.seeds} seed(s) x actor and two critics, with their targets and "
                f"Adam's moments, float32), more than this machine's {ram / 2**30:.1f} GiB; "
                "give narrower or fewer hidden layers"
            )


def check_counts(c) -> None:
    """Refuse the counts of a config that size memory before the replay buffers are made,
    where they do not fit: the simulated tasks (one per seed, and ``eval_episodes`` more per
    seed for the test episodes) and the evaluation curves (``steps / eval_every`` rows per
    seed).

    Args:
      c: the config, every field checked.
    """
    check_fits(
        f"seeds {c.seeds} x (1 + eval_episodes {c.eval_episodes}) =",
        c.seeds * (1 + c.eval_episodes),
        ENV_BYTES,
        "the simulated tasks (one per seed to train in, eval_episodes per seed to test in)",
        advice="lower seeds or eval_episodes",
    )
    evaluations = c.steps // c.eval_every + 1
    check_fits(
        "steps",
        c.steps,
        EVAL_BYTES * c.seeds / c.eval_every,
        f"the evaluation curves ({evaluations} evaluations of {c.seeds} seed(s), one every "
        f"eval_every = {c.eval_every} steps)",
        advice="lower steps or raise eval_every",
    )
