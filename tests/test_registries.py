"""The registries of methods, splits and evaluation variants: one definition each, typed, read back
from JSON and the CLI as plain names."""

from __future__ import annotations

import json

import pytest

from gcl import config
from gcl.algorithms.settings import TrainSettings
from gcl.errors import UserError
from gcl.ioc.settings import METHODS
from gcl.pipelines.config import EvalSettings, stage_settings
from gcl.pipelines.evaluate import VARIANTS, canonical_variant
from gcl.splits import EVAL, EVAL_STREAMS, FIXED, Split, parse_splits


def test_every_method_is_a_setting_and_says_what_it_samples() -> None:
    assert list(METHODS) == ["gcl", "relent", "piirl", "bc"]
    for name, method in METHODS.items():
        ioc = TrainSettings(ioc={"method": name}).ioc
        assert ioc.kind is method and ioc.fixed_sampler == method.fixed_sampler
    assert not METHODS["bc"].learns_cost and all(METHODS[m].learns_cost for m in ("gcl", "relent", "piirl"))
    assert [METHODS[m].batches_per_condition for m in ("gcl", "relent", "piirl")] == [1, 2, 2]
    assert not METHODS["piirl"].importance_weights and METHODS["relent"].importance_weights
    with pytest.raises(UserError, match="train.ioc.method: 'maxent' is not one of gcl, relent, piirl, bc"):
        stage_settings("train", {"task": "nav2d", "ioc": {"method": "maxent"}})


def test_splits_are_typed_and_written_as_their_names() -> None:
    settings = stage_settings("eval", {"conditions": "test,random"})
    assert settings.conditions == (Split.TEST, Split.RANDOM)
    assert all(type(s) is Split for s in settings.conditions)
    assert json.loads(json.dumps(config.to_dict(settings)))["conditions"] == ["test", "random"]
    assert type(config.to_dict(TrainSettings(split="val"))["split"]) is str
    assert TrainSettings(split="val").split is Split.VAL
    assert parse_splits(["val"]) == (Split.VAL,)
    assert set(FIXED) < set(EVAL) and set(EVAL_STREAMS) == set(EVAL)
    with pytest.raises(ValueError, match="'random' is not one of train, val, test"):
        parse_splits("random", FIXED)
    with pytest.raises(UserError, match="train.split: 'random' is not one of train, val, test"):
        stage_settings("train", {"task": "nav2d", "split": "random"})
    assert EvalSettings().conditions == (Split.TRAIN,)


def test_variants_read_old_report_names() -> None:
    assert list(VARIANTS) == ["initial", "controller", "reopt", "global"]
    assert VARIANTS["global"].global_policy and not VARIANTS["controller"].global_policy
    assert not VARIANTS["initial"].learned
    assert canonical_variant({"variant": "policy", "method": "gcl"}) == "controller"
    assert canonical_variant({"variant": "policy", "method": "bc"}) == "global"
    assert canonical_variant({"variant": "reopt", "method": "gcl"}) == "reopt"
