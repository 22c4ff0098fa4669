"""SAC and TD3 with uniform or prioritized replay, with or without BIRIS (Sec. 4.3, 5.3).

- ``ExperimentConfig`` (``make_config``, ``table2_configs``, ``all_combinations``): one typed
  config per {sac, td3} x {uniform, per} x {BIRIS alpha or off} run, Tianshou's defaults.
- ``make_sac`` / ``make_td3``: the agents as pure functions (``state, metrics =
  update(state, batch, key, actor_step)``); ``make_sac_losses`` / ``make_td3_losses`` the
  pure losses, which read only gamma, the noises and the ``BirisSettings``.
- ``Trainer`` / ``train``: N seeds in one process with a vmapped update, evaluation with
  the reuse error of Sec. 4.3, checkpoints that resume exactly.
- ``run_training``: the one driver of a run (``biris train`` and the sweep's jobs);
  ``RunResult``: its result as plain data (``per_seed()``: each seed's, with its policy).
- ``Policy``: the trained actors as an object (``Trainer.policy()``, ``RunResult.policy``,
  ``Policy.load``): ``act(obs)``, ``save(path)``; ``evaluate_policy(policy, env, ...)``:
  test episodes with Stable-Baselines3's names and returns; ``save_policy`` /
  ``load_policy``: the file underneath (data, never pickle).
"""

import lazy_loader

# imported on first use, so that `biris --help` and argument errors need no JAX
__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "common": ["Agent", "Batch"],
        "config": [
            "DEFAULT_BIRIS_ALPHA",
            "BirisSettings",
            "PAPER_TASKS",
            "ExperimentConfig",
            "all_combinations",
            "default_warmup",
            "make_config",
            "table2_configs",
        ],
        "sac": ["SACState", "make_sac", "make_sac_losses"],
        "td3": ["TD3State", "make_td3", "make_td3_losses"],
        "driver": ["make_trainer", "run_training", "train_to_end"],
        "policy": ["Policy", "evaluate_policy"],
        "env_source": ["PolicyEnv"],
        "result": ["EVAL_FIELDS", "RunResult", "SeedResult", "diverged_records", "diverged_text"],
        "saved_policy": ["load_policy", "save_policy"],
        "factory": ["make_agent"],
        "divergence": ["NonFiniteLossError"],
        "training": ["Trainer", "train"],
    },
)
