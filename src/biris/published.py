"""The published numbers biris compares itself with, in one place.

- ``PAPER_TABLE1``: the paper's Table 1, relative reuse bias by (task id, m, method).
- ``PAPER_TABLE2``: the paper's Table 2, best return (mean, std over 10 seeds, 1M steps)
  by (config name, task).
- ``TIANSHOU_CURVES``: Tianshou's published MuJoCo learning curves, by (algo, task) and
  number of gradient updates.

Plain data: importing this module costs nothing.
"""

from __future__ import annotations

PAPER_TABLE1_TASKS = (
    "MiniGrid-Empty-5x5-v0",
    "MiniGrid-Empty-Random-5x5-v0",
    "MiniGrid-Empty-6x6-v0",
    "MiniGrid-Empty-Random-6x6-v0",
    "MiniGrid-Empty-8x8-v0",
    "MiniGrid-Empty-16x16-v0",
)
"""Table 1's columns."""
PAPER_TABLE2_TASKS = (
    "Ant-v5",
    "HalfCheetah-v5",
    "Humanoid-v5",
    "Walker2d-v5",
    "InvertedPendulum-v5",
)
"""Table 2's columns (gymnasium's v5 versions of the paper's tasks)."""

PAPER_METHODS = ("PG+IS", "PG+WIS", "PG+IS+BIRIS", "PG+WIS+BIRIS")
"""The four methods of Table 1, in its row order."""

# The paper's Table 1 (relative reuse bias), columns in PAPER_TABLE1_TASKS order.
_PAPER_ROWS = {
    30: [
        [0.57, 0.26, 0.86, 0.55, 2.04, 19.04],
        [0.36, 0.24, 0.72, 0.43, 1.50, 5.75],
        [0.19, 0.08, 0.11, 0.25, 0.47, 0.43],
        [0.16, 0.12, 0.17, 0.28, 0.23, 0.05],
    ],
    40: [
        [0.38, 0.24, 0.67, 0.29, 1.99, 80.62],
        [0.20, 0.21, 0.49, 0.32, 1.20, 4.75],
        [0.23, 0.18, 0.29, 0.25, 0.39, 0.44],
        [0.21, 0.14, 0.25, 0.24, 0.26, 0.51],
    ],
    50: [
        [0.44, 0.21, 0.60, 0.42, 2.01, 13.40],
        [0.26, 0.22, 0.51, 0.31, 1.22, 4.65],
        [0.23, 0.20, 0.17, 0.11, 0.23, 0.26],
        [0.14, 0.18, 0.25, 0.16, 0.24, 0.21],
    ],
}
PAPER_TABLE1: dict[tuple[str, int, str], float] = {
    (task, m, method): rows[i][j]
    for m, rows in _PAPER_ROWS.items()
    for i, method in enumerate(PAPER_METHODS)
    for j, task in enumerate(PAPER_TABLE1_TASKS)
}
"""The paper's Table 1: relative reuse bias by (task id, buffer size m, method)."""


# The paper's Table 2 (best return, mean +- std over 10 seeds, 1M steps), by our config name.
_PAPER_TABLE2_ROWS = {
    "sac": [(5797.9, 492.1), (12096.6, 597.7), (5145.4, 567.4), (4581.1, 541.4), (1000.0, 0.0)],
    "sac+per": [
        (6133.5, 269.0),
        (11695.1, 603.2),
        (4860.8, 1117.1),
        (4320.5, 392.5),
        (1000.0, 0.0),
    ],
    "sac+biris": [
        (5843.8, 159.9),
        (12516.5, 613.3),
        (5466.1, 493.9),
        (4836.3, 405.6),
        (1000.0, 0.0),
    ],
    "td3": [(5215.7, 488.2), (10147.6, 1291.6), (5012.9, 211.1), (4223.0, 350.5), (1000.0, 0.0)],
    "td3+per": [(5351.1, 530.1), (10091.4, 830.3), (4365.5, 608.3), (3879.6, 557.2), (1000.0, 0.0)],
    "td3+biris": [
        (5675.1, 132.6),
        (10774.2, 907.0),
        (5117.9, 181.6),
        (4189.4, 485.9),
        (1000.0, 0.0),
    ],
}
PAPER_TABLE2: dict[tuple[str, str], tuple[float, float]] = {
    (name, env): v
    for name, row in _PAPER_TABLE2_ROWS.items()
    for env, v in zip(PAPER_TABLE2_TASKS, row)
}
"""(config name, task) -> the paper's (mean, std); Table 2's columns are PAPER_TABLE2_TASKS."""

# Tianshou's published MuJoCo learning curves (mean +- std over 10 seeds of the test return),
# read off thu-ml/tianshou docs/_static/js/mujoco/benchmark/<task>-v3/result.json. Their x
# axis counts environment steps *after* the random warm-up (10k for SAC, 25k for TD3), that
# is gradient updates; the tasks are the v3 versions of our v5 ones. Kept at the update
# counts that laptop budgets reach.
_TIANSHOU_UPDATES = (
    5_000,
    10_000,
    15_000,
    20_000,
    25_000,
    30_000,
    50_000,
    75_000,
    90_000,
    100_000,
    150_000,
    175_000,
    190_000,
    200_000,
)
_TIANSHOU_ROWS = {
    ("sac", "HalfCheetah-v5"): [
        (10.2, 23.2),
        (865.4, 486.6),
        (1814.3, 570.1),
        (2641.1, 503.3),
        (3365.0, 417.6),
        (3525.4, 501.1),
        (4747.2, 345.0),
        (5851.5, 371.9),
        (6212.8, 437.2),
        (6514.6, 514.2),
        (7464.9, 720.8),
        (7943.5, 887.9),
        (7877.4, 762.8),
        (8207.6, 928.3),
    ],
    ("td3", "HalfCheetah-v5"): [
        (-491.8, 108.8),
        (-262.0, 291.8),
        (939.4, 527.7),
        (1252.1, 495.5),
        (2023.2, 523.9),
        (2470.4, 572.3),
        (3891.1, 538.9),
        (4715.3, 387.3),
        (5098.3, 380.6),
        (5335.8, 376.5),
        (6110.8, 399.8),
        (6488.1, 564.2),
        (6623.9, 606.1),
        (6720.7, 617.2),
    ],
    ("sac", "Walker2d-v5"): [
        (384.2, 91.1),
        (311.5, 92.5),
        (341.6, 61.7),
        (332.7, 100.0),
        (381.5, 156.4),
        (397.0, 101.5),
        (695.4, 413.9),
        (887.8, 670.6),
        (843.5, 707.1),
        (1305.2, 795.1),
        (1981.0, 1216.3),
        (2230.1, 1255.8),
        (2449.8, 1421.6),
        (2530.5, 1300.1),
    ],
    ("td3", "Walker2d-v5"): [
        (158.8, 149.1),
        (328.1, 149.4),
        (233.9, 69.3),
        (201.1, 80.6),
        (225.4, 94.8),
        (239.6, 96.1),
        (302.3, 90.5),
        (372.7, 84.5),
        (388.8, 102.2),
        (483.2, 173.9),
        (734.8, 482.4),
        (661.2, 281.8),
        (824.0, 398.4),
        (941.3, 365.0),
    ],
}
TIANSHOU_CURVES: dict[tuple[str, str], dict[int, tuple[float, float]]] = {
    key: dict(zip(_TIANSHOU_UPDATES, row, strict=True)) for key, row in _TIANSHOU_ROWS.items()
}
"""(algo, task) -> {gradient updates: Tianshou's (mean, std) test return} (see above)."""
