"""``make_agent``: the SAC or TD3 ``Agent`` of a config, the one place that picks between
``biris.agents.sac`` and ``biris.agents.td3`` (the trainer, a policy's programs and a saved
policy's schema all build their agent through it)."""

from __future__ import annotations

from biris._checks import check_int
from biris.agents.config import ExperimentConfig, check_config, check_hidden
from biris.agents.sac import make_sac
from biris.agents.td3 import make_td3


def make_agent(cfg: ExperimentConfig, obs_dim: int, act_dim: int):
    """The ``Agent`` of ``cfg``'s algorithm.

    Args:
      cfg: the run's config.
      obs_dim: the observation dimension.
      act_dim: the action dimension.

    Returns:
      ``make_sac`` or ``make_td3`` of it.
    """
    check_config("cfg", cfg)
    check_int("obs_dim", obs_dim, minimum=1)
    check_int("act_dim", act_dim, minimum=1)
    check_hidden(cfg.hidden)
    return (make_sac if cfg.algo == "sac" else make_td3)(cfg, obs_dim, act_dim)
