"""ExperimentConfig: resolved and checked once, when it is made; the fields as given stay
unchecked until then (what ``biris train`` parses)."""

from __future__ import annotations

import dataclasses

import pytest

from biris.agents.config import ExperimentConfig, ExperimentFields, make_config
from biris.errors import InputError


def test_a_config_holds_its_algorithm_defaults_from_when_it_is_made():
    sac, td3 = make_config("sac", steps=20_000), make_config("td3")
    assert (sac.actor_lr, sac.critic_lr, sac.warmup) == (1e-3, 1e-3, 2_000)
    assert (td3.actor_lr, td3.critic_lr, td3.warmup) == (3e-4, 3e-4, 25_000)
    assert sac.checkpoint_every is None  # no default to fill: None keeps its meaning
    given = make_config("td3", actor_lr=1e-4, warmup=300, checkpoint_every=50)
    assert (given.actor_lr, given.critic_lr, given.warmup) == (1e-4, 3e-4, 300)
    assert given.checkpoint_every == 50
    assert dataclasses.replace(sac, seed=3).warmup == 2_000  # a copy is checked again


def test_a_bad_field_is_refused_when_the_config_is_made():
    with pytest.raises(InputError, match="steps must be an integer >= 1, got 0"):
        ExperimentConfig(steps=0)
    with pytest.raises(InputError, match=r"batch_size must be <= .* = 10\), got 256"):
        make_config("sac", warmup=10)
    with pytest.raises(InputError, match="algo must be one of 'sac', 'td3', got 'ppo'"):
        ExperimentConfig(algo="ppo")
    with pytest.raises(InputError, match="gamma must be"):
        dataclasses.replace(make_config("sac"), gamma=2.0)


def test_the_fields_as_given_are_checked_only_as_a_config():
    fields = ExperimentFields(steps=0, warmup=None)
    assert fields.warmup is None and fields.steps == 0
    with pytest.raises(InputError, match="steps must be an integer >= 1, got 0"):
        ExperimentConfig.of(fields)
    cfg = ExperimentConfig.of(ExperimentFields(algo="td3", steps=5_000))
    assert cfg == make_config("td3", steps=5_000) and cfg.warmup == 500
