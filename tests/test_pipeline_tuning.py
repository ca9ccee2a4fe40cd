"""The extraction's tuning model: one source, every value documented, the config keys wired through."""

from __future__ import annotations

import dataclasses

from smartweldd.config import Config, PipelineConfig
from smartweldd.pipeline.tuning import DEFAULT, Tuning, describe, tuning_from_config


def test_every_tuning_value_has_a_unit_and_a_reason() -> None:
    for name, _default, unit, reason, _cfg in describe():
        assert unit.strip(), name
        assert len(reason) > 10, name


def test_user_settable_values_are_exactly_config_keys_with_equal_defaults() -> None:
    cfg = PipelineConfig()
    for f in dataclasses.fields(Tuning):
        if f.metadata["config"]:
            assert f.name in PipelineConfig.model_fields, f.name
            assert getattr(cfg, f.name) == f.default, f.name


def test_config_values_reach_the_tuning() -> None:
    cfg = Config.model_validate({"pipeline": {"min_line_mm": 22.0, "corner_min_deg": 35.0}}).pipeline
    tun = tuning_from_config(cfg)
    assert tun.min_line_mm == 22.0 and tun.corner_min_deg == 35.0
    assert tun.step_mm == DEFAULT.step_mm  # not user-settable: unchanged
