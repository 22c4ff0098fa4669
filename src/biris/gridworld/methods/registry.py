"""The plugin interface of the MiniGrid harness's training methods.

A *family* is one way of training the policy on its buffer: an objective to minimise
(the estimator's J_hat, plus a penalty or a constraint) with one coefficient, and which
part of the buffer trains and which judges the policy. A family lives in one module of
this package (or of one's own) and registers itself with ``register_family``; a
``biris.gridworld.cell.Method`` names its family, and the harness looks the family up by
that name. The harness, the ``minigrid`` job kind, the report and the claims never name a
concrete family.

Objectives are written with JAX, but the module that registers a family must import
without JAX (argument checks run before any JAX is loaded): import ``jax`` inside the
loss function.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

from biris._checks import check_real
from biris.errors import InputError

Split = Literal["none", "half", "cross"]
"""Which data trains a family's policies and which judges them (see ``Family.split``)."""
SPLITS: tuple[str, ...] = ("none", "half", "cross")
"""The values of ``Split``."""


class TrainInputs(NamedTuple):
    """What an objective sees for one (method, seed), as JAX arrays.

    Attributes:
        log_w: ``(m_stream,)`` trajectory log-weights ``log w_i = sum_t log pi(a_t|s_t) -
            log pi_hat(a_t|s_t)`` against the behaviour policy (differentiable).
        returns: ``(m_stream,)`` undiscounted returns ``R_i``.
        mask: ``(m_stream,)`` booleans: the trajectories the method trains on.
        counts_u: ``(m_stream, U, A)`` visit counts per distinct image and action.
        logp_u: ``(U, A)`` log pi per distinct image (differentiable).
        logp_ref_u: ``(U, A)`` log pi_hat per distinct image (no gradient).
    """

    log_w: Any
    returns: Any
    mask: Any
    counts_u: Any
    logp_u: Any
    logp_ref_u: Any


Loss = Callable[[TrainInputs, str, Any], Any]
"""``loss(inputs, estimator, coef) -> scalar``: what gradient descent minimises;
``estimator`` is ``"is"`` or ``"wis"`` (static), ``coef`` the family's coefficient (a
traced float32 scalar: the methods of one family are batched over it)."""


@dataclass(frozen=True)
class Family:
    """A registered training family of the MiniGrid harness.

    Attributes:
        name: the registry key, used in method specs ``"name"`` or ``"name:coef"``.
        loss: the objective to minimise (see ``Loss``).
        label: the method name, a format string with ``{E}`` (the estimator in capitals)
            and ``{coef}``, e.g. ``"{E}+PPO eps={coef:g}"``.
        coef: what the coefficient is called in messages (``"alpha"``, ``"eps"``); empty
            for a family without one (its coefficient is then always 0).
        low: the smallest coefficient allowed (``low_open``: excluded).
        high: the largest coefficient allowed (``high_open``: excluded).
        low_open: whether ``low`` itself is excluded.
        high_open: whether ``high`` itself is excluded.
        split: ``"none"`` (train and judge on the whole buffer), ``"half"`` (train on the
            first half, judge on the second) or ``"cross"`` (two policies, each trained
            on one half and judged on the other; their figures are averaged).
        description: one line for listings and reports.
    """

    name: str
    loss: Loss
    label: str
    coef: str = ""
    low: float = 0.0
    high: float = 3.4028234663852886e38
    low_open: bool = False
    high_open: bool = False
    split: Split = "none"
    description: str = ""

    def check_coef(self, value) -> float:
        """The coefficient checked against the family's range.

        Args:
            value: the coefficient a method gives.

        Returns:
            It as a float.

        Raises:
            InputError: outside the range (naming the family's coefficient), or nonzero
                for a family without a coefficient.
        """
        if not self.coef:
            if value not in (0, 0.0):
                raise InputError(f"the family {self.name!r} takes no coefficient, got {value!r}")
            return 0.0
        return check_real(
            self.coef,
            value,
            low=self.low,
            high=self.high,
            low_open=self.low_open,
            high_open=self.high_open,
        )


_FAMILIES: dict[str, Family] = {}


def register_family(family: Family) -> Family:
    """Make ``family`` available to ``Method`` by its name.

    Args:
        family: the family; its name must be new, of the characters a-z 0-9 and '-'.

    Returns:
        The family (so a module can write ``FAMILY = register_family(Family(...))``).

    Raises:
        InputError: a name taken by another family, a malformed name or an unknown split.
    """
    name = family.name
    if not name or not all(c.isalnum() and not c.isupper() or c == "-" for c in name):
        raise InputError(f"a family name is made of a-z, 0-9 and '-', got {name!r}")
    if family.split not in SPLITS:
        raise InputError(f"split must be one of {SPLITS}, got {family.split!r}")
    known = _FAMILIES.get(name)
    if known is not None and known != family:
        raise InputError(f"a family named {name!r} is already registered")
    _FAMILIES[name] = family
    return family


def get_family(name: str) -> Family:
    """The registered family called ``name``.

    Args:
        name: a registered family's name.

    Returns:
        The family.

    Raises:
        InputError: no family of that name (the message lists the registered ones).
    """
    try:
        return _FAMILIES[name]
    except KeyError:
        raise InputError(f"unknown method family {name!r}; registered: {families()}") from None


def families() -> tuple[str, ...]:
    """The names of the registered families, in registration order.

    Returns:
        A tuple of names.
    """
    return tuple(_FAMILIES)


def estimate(estimator: str, log_w, returns, mask):
    """The buffer's estimate of J from (possibly modified) trajectory log-weights.

    Args:
        estimator: ``"is"``, ``(1/m) sum_i w_i R_i`` (eq. 1), or ``"wis"``,
            ``sum_i w_i R_i / sum_i w_i``, over the trajectories where ``mask`` holds.
        log_w: ``(m_stream,)`` log-weights.
        returns: ``(m_stream,)`` returns.
        mask: ``(m_stream,)`` booleans.

    Returns:
        The estimate, a scalar (differentiable in ``log_w``).
    """
    from biris.ope import ordinary_is_from_weights, weighted_is_from_weights

    fn = ordinary_is_from_weights if estimator == "is" else weighted_is_from_weights
    return fn(log_w, returns, mask=mask)
