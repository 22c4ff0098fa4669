"""biris beside other RL libraries (optional extras; torch is never in the core install).

- ``biris.integrations.torch_forms``: the BIRIS ratios and penalty as torch functions,
  equal to those of ``biris.regularizers`` (needs torch).
- ``biris.integrations.sb3``: Stable-Baselines3 SAC and TD3 with BIRIS, a replay buffer that
  stores each transition's behaviour log-density, and a callback that logs the
  actor-critic reuse error (the ``sb3`` extra: ``pip install torch==2.13.0`` first, the CPU
  wheel, then ``pip install -e '.[sb3]'``).

docs/integrations.md says what biris offers with SB3, SBX, CleanRL, Tianshou and Minari.
"""
