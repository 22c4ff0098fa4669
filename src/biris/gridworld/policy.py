"""The paper's MiniGrid policy: a small CNN on the 7x7x3 image, 7 action logits.

Architecture (the paper's public code):
Conv(3->16, 2x2) - ReLU - MaxPool(2) - Conv(16->32, 2x2) - ReLU - Conv(32->64, 2x2) - ReLU,
then Linear(64->64) - Tanh - Linear(64->7). The image's raw integer codes are the input.

Initialisation matters a great deal for the size of the reuse bias:
``init="torch"`` (default) reproduces PyTorch's default, every weight and bias uniform in
+-1/sqrt(fan_in); ``init="flax"`` is flax's default (lecun-normal weights, zero biases),
which gives a more peaked behaviour policy and much larger log-ratios.
"""

from __future__ import annotations

import functools
import math

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from biris.errors import InputError
from biris.gridworld.cell import INITS, Init


def _torch_uniform(fan_in: int):
    bound = 1.0 / math.sqrt(fan_in)

    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return init


class PatchConv2x2(nn.Module):
    """A 2x2 'VALID' convolution computed as one matmul over extracted patches.

    The same function as ``nn.Conv(features, (2, 2), padding="VALID")`` (same kernel
    layout (2, 2, in, out)), but when many networks are evaluated under ``jax.vmap``
    it becomes a batched matmul: XLA's CPU convolution with batched kernels (a grouped
    convolution) was ~100x slower here.
    """

    features: int
    kernel_init: object = nn.initializers.lecun_normal()
    bias_init: object = nn.initializers.zeros_init()

    @nn.compact
    def __call__(self, x):
        in_ch = x.shape[-1]
        kernel = self.param("kernel", self.kernel_init, (2, 2, in_ch, self.features))
        bias = self.param("bias", self.bias_init, (self.features,))
        patches = jnp.concatenate(
            [
                x[..., i : x.shape[-3] - 1 + i, j : x.shape[-2] - 1 + j, :]
                for i in (0, 1)
                for j in (0, 1)
            ],
            axis=-1,
        )  # (..., H-1, W-1, 4*in) ordered (i, j, channel) like the kernel
        return patches @ kernel.reshape(4 * in_ch, self.features) + bias


def _max_pool_2x2(x):
    *lead, h, w, c = x.shape
    x = x[..., : h // 2 * 2, : w // 2 * 2, :].reshape(*lead, h // 2, 2, w // 2, 2, c)
    return x.max(axis=(-4, -2))


class MiniGridCNN(nn.Module):
    """Logits of the 7 MiniGrid actions from ``(..., 7, 7, 3)`` images."""

    n_actions: int = 7
    initializer: Init = "torch"  # not "init": that is flax's Module.init

    def _layer_kwargs(self, fan_in: int) -> dict:
        if self.initializer == "torch":
            return dict(kernel_init=_torch_uniform(fan_in), bias_init=_torch_uniform(fan_in))
        return {}

    @nn.compact
    def __call__(self, image: jax.Array) -> jax.Array:
        x = image.astype(jnp.float32)
        for features, in_ch in ((16, 3), (32, 16), (64, 32)):
            x = nn.relu(PatchConv2x2(features, **self._layer_kwargs(4 * in_ch))(x))
            if features == 16:
                x = _max_pool_2x2(x)
        x = x.reshape(*x.shape[:-3], -1)  # (..., 64): the spatial size is 1x1 here
        x = jnp.tanh(nn.Dense(64, **self._layer_kwargs(64))(x))
        return nn.Dense(self.n_actions, **self._layer_kwargs(64))(x)


@functools.cache
def _param_shapes(net: MiniGridCNN):
    image = jax.ShapeDtypeStruct((1, 7, 7, 3), jnp.uint8)
    return jax.eval_shape(net.init, jax.random.key(0), image)


def init_params(net: MiniGridCNN, seeds) -> dict:
    """Initial parameters of one network per seed, stacked on a leading axis.

    Drawn with numpy from ``default_rng([seed, 0])``: no compilation and the same network
    for a seed whether it is initialised alone or in a batch. ``torch``: every weight and
    bias uniform in +-1/sqrt(fan_in) (PyTorch's default, the public script's network);
    ``flax``: lecun-normal weights (truncated normal, variance 1/fan_in) and zero biases.

    Args:
      net: the network (``make_policy``), whose ``initializer`` picks the scheme.
      seeds: the seeds.

    Returns:
      The parameters, a pytree whose leaves have a leading axis of ``len(seeds)``.
    """
    shapes = _param_shapes(net)
    leaves, treedef = jax.tree_util.tree_flatten_with_path(shapes)
    fan_in = {}
    for path, leaf in leaves:  # kernels come with their layer's name: (..., in, out)
        if path[-1].key == "kernel":
            fan_in[path[:-1]] = int(np.prod(leaf.shape[:-1]))
    out = []
    for seed in seeds:
        rng = np.random.default_rng([int(seed), 0])
        params = []
        for path, leaf in leaves:
            fan = fan_in[path[:-1]]
            if net.initializer == "torch":
                bound = 1.0 / math.sqrt(fan)
                value = rng.uniform(-bound, bound, leaf.shape)
            elif path[-1].key == "kernel":
                std = math.sqrt(1.0 / fan) / _TRUNC_STD
                value = std * stats.truncnorm.rvs(-2, 2, size=leaf.shape, random_state=rng)
            else:
                value = np.zeros(leaf.shape)
            params.append(value.astype(np.float32))
        out.append(params)
    stacked = [np.stack(p) for p in zip(*out)]
    return jax.tree_util.tree_unflatten(treedef, stacked)


# std of the standard normal truncated to [-2, 2] (flax's truncated_normal correction)
_TRUNC_STD = 0.87962566103423978


def make_policy(init: Init = "torch", n_actions: int = 7) -> MiniGridCNN:
    """The CNN policy of the public MiniGrid script, with the given initialisation.

    Conv(16, 2x2)-ReLU-MaxPool(2)-Conv(32, 2x2)-ReLU-Conv(64, 2x2)-ReLU, then
    Linear(64)-Tanh-Linear(n_actions), on the 7x7x3 image.

    Args:
      init: ``"torch"`` (PyTorch's default, the paper's) or ``"flax"``.
      n_actions: the number of actions (MiniGrid: 7).

    Returns:
      The ``MiniGridCNN`` module.
    """
    if init not in INITS:
        raise InputError(f"init must be one of {INITS}, got {init!r}")
    return MiniGridCNN(n_actions=n_actions, initializer=init)
