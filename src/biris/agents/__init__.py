"""SAC and TD3 with uniform or prioritized replay, with or without BIRIS (Sec. 4.3, 5.3).

- ``ExperimentConfig`` (``make_config``, ``table2_configs``, ``all_combinations``): one typed
  config per {sac, td3} x {uniform, per} x {BIRIS alpha or off} run, Tianshou's defaults.
- ``make_sac`` / ``make_td3``: the agents as pure functions (``state, metrics =
  update(state, batch, key, actor_step)``); ``make_sac_losses`` / ``make_td3_losses`` the
  pure losses.
- ``Trainer`` / ``train``: N seeds in one process with a vmapped update, evaluation with
  the reuse error of Sec. 4.3, checkpoints that resume exactly.
"""

from biris.agents.common import Agent, Batch
from biris.agents.config import (
    DEFAULT_BIRIS_ALPHA,
    PAPER_TASKS,
    ExperimentConfig,
    all_combinations,
    make_config,
    table2_configs,
)
from biris.agents.sac import SACState, make_sac, make_sac_losses
from biris.agents.td3 import TD3State, make_td3, make_td3_losses
from biris.agents.training import NonFiniteLossError, RunResult, Trainer, make_agent, train

__all__ = [
    "DEFAULT_BIRIS_ALPHA",
    "PAPER_TASKS",
    "Agent",
    "Batch",
    "ExperimentConfig",
    "NonFiniteLossError",
    "RunResult",
    "SACState",
    "TD3State",
    "Trainer",
    "all_combinations",
    "make_agent",
    "make_config",
    "make_sac",
    "make_sac_losses",
    "make_td3",
    "make_td3_losses",
    "table2_configs",
    "train",
]
