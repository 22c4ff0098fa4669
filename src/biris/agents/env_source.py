"""The env a run was trained on: its record in a policy, and how to make it again.

- ``PolicyEnv``: what a policy records of its env (the ``env`` field of a saved policy's
  header): its name, a task id or a factory's dotted path, its sizes and action bounds.
- ``make_env_from(env)``: the env of an id, a dotted path ``"module:factory"`` or a
  factory, as ``biris evaluate --env`` takes it; ``env_label`` and ``factory_path``: the
  name and the importable path a run records of its env.
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass

from biris.agents.config import ExperimentFields
from biris.errors import InputError

DEFAULT_ENV = next(f.default for f in dataclasses.fields(ExperimentFields) if f.name == "env")
"""``ExperimentConfig.env``'s default: with ``env_fn`` given, a run left at it takes the
label of its env instead (``env_label``)."""


def env_label(env) -> str:
    """The name of a run on ``env``: its registered id (``env.spec.id``), else the class
    of the unwrapped env.

    Args:
      env: a ``gymnasium.Env``, wrapped or not.

    Returns:
      ``env.spec.id``, or the class name of ``env.unwrapped`` when it has no spec.
    """
    spec = getattr(env, "spec", None)
    if spec is not None and getattr(spec, "id", None):
        return str(spec.id)
    return type(getattr(env, "unwrapped", env)).__name__


def factory_path(fn) -> str | None:
    """The dotted path ``"module:name"`` of a factory that another process can import,
    else None (a lambda, a local function, anything defined in ``__main__``).

    Args:
      fn: a callable returning a ``gymnasium.Env`` (a function or a class).

    Returns:
      ``"module:qualname"`` where importing ``module`` and taking ``qualname`` gives
      ``fn`` back, else None.
    """
    module = getattr(fn, "__module__", None)
    name = getattr(fn, "__qualname__", None)
    if not module or not name or module == "__main__" or "<" in name:
        return None
    try:
        found = importlib.import_module(module)
        for part in name.split("."):
            found = getattr(found, part)
    except (ImportError, AttributeError):
        return None
    return f"{module}:{name}" if found is fn else None


def _factory_of(name: str):
    """The callable a dotted path ``"module:factory"`` names; None where ``module`` has no
    such attribute (then ``name`` may be gymnasium's own ``"module:Task-v0"``)."""
    module, _, attr = name.partition(":")
    try:
        found = importlib.import_module(module)
    except ImportError as err:
        raise InputError(
            f"env {name!r}: cannot import module {module!r} ({err}); it must be installed "
            "or on PYTHONPATH"
        ) from None
    if not all(part.isidentifier() for part in attr.split(".")):
        return None
    for part in attr.split("."):
        found = getattr(found, part, None)
    if found is None:
        return None
    if not callable(found):
        raise InputError(
            f"env {name!r}: {module}.{attr} must be a callable returning a gymnasium.Env"
        )
    return found


def make_env_from(env):
    """A fresh env from a registered task id, a dotted path or a factory.

    Args:
      env: a registered Gymnasium task id (``"Pendulum-v1"``, also gymnasium's
        ``"module:Task-v0"``, which imports ``module`` first), a dotted path
        ``"module:factory"`` to a callable returning a ``gymnasium.Env`` (a function or
        an env class, as sweep kinds are named), or such a callable itself.

    Returns:
      ``(env, name)``: the new ``gymnasium.Env`` and the name it goes by in messages.
    """
    from biris.agents.envs import build_env, make_env

    if isinstance(env, str) and env:
        fn = _factory_of(env) if ":" in env else None
        if fn is not None:
            return build_env(env, fn), env
        try:
            return make_env(env), env
        except InputError as err:
            if ":" not in env:
                raise
            module, _, attr = env.partition(":")
            raise InputError(
                f"env {env!r}: module {module!r} has no factory {attr!r}, and it is no "
                f"registered task id ({err})"
            ) from None
    if callable(env):
        name = factory_path(env) or getattr(env, "__name__", type(env).__name__)
        return build_env(name, env), name
    raise InputError(
        "env must be a gymnasium.Env, a registered task id, a dotted path 'module:factory' "
        f"or a factory () -> gymnasium.Env, got {env!r}"
    )


@dataclass(frozen=True)
class PolicyEnv:
    """What a policy records of the env it was trained on (the ``env`` field of a saved
    policy's header).

    ``name`` is the run's label (``ExperimentConfig.env``). ``id`` (a registered task id)
    and ``factory`` (a dotted path ``"module:factory"``) say how to make the env again;
    ``evaluate_policy`` and ``biris evaluate`` use the factory, else the id, when no env
    is given. Neither is recorded for a run with wrappers (they are code, not data: pass
    the env to evaluate on). The sizes and the action bounds let ``Policy.act`` map the
    actor's output in [-1, 1] to the env's action without making the env; None where a
    file does not hold them (then they come from the env of ``id``)."""

    name: str
    id: str | None = None
    factory: str | None = None
    obs_dim: int | None = None
    act_dim: int | None = None
    action_low: tuple[float, ...] | None = None
    action_high: tuple[float, ...] | None = None

    def to_json(self) -> dict:
        """The record as JSON data (the ``env`` field of a saved policy's header).

        Returns:
          A dict of the fields, the bounds as lists.
        """
        return dataclasses.asdict(self) | {
            "action_low": None if self.action_low is None else list(self.action_low),
            "action_high": None if self.action_high is None else list(self.action_high),
        }

    @classmethod
    def from_json(cls, d) -> PolicyEnv:
        """The record a saved policy's header holds.

        Args:
          d: the ``env`` field of the header (``to_json``'s output); unknown fields are dropped.

        Returns:
          The ``PolicyEnv``. InputError if ``d`` is not a table with a ``name``.
        """
        if not isinstance(d, dict) or not isinstance(d.get("name"), str):
            raise InputError(f"the env record of a saved policy must be a table, got {d!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        d = {k: v for k, v in d.items() if k in names}
        for k in ("action_low", "action_high"):
            if d.get(k) is not None:
                d[k] = tuple(float(x) for x in d[k])
        return cls(**d)

    def source(self) -> str | None:
        """How to make this env again.

        Returns:
          The dotted path ``"module:factory"``, else the task id, else None.
        """
        return self.factory or self.id
