"""The spec's ``[growth]`` table: which plan grows, by which rule, over which training episodes.

``rplan grow`` (:mod:`pipeline.cli_grow`) runs it; a build runs it after its validation when
``enabled``. The stage is :mod:`pipeline.grow_steps`; the rules :mod:`rplan.plan.growth`.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field, field_validator, model_serializer

from rplan.physics.bounds import Bound
from rplan.plan.growth import GROWTH_RULES, NO_CAP, TUNING_SEEDS
from rplan.plan.plan_params import VARIANT_METHODS

from .presets import preset_names
from .spec_ranges import COUNT, COUNTS, ranged
from .spec_tables import STRICT_CONFIG

#: The plan variants a parent may name (the build's variants and the radius rule).
PARENT_VARIANTS = ("radius",) + VARIANT_METHODS
#: Most training episodes of one growth run (~an hour at the measured throughput).
MAX_TRAINING_EPISODES = 100_000
TRAINING_SEED = Bound(TUNING_SEEDS.start, TUNING_SEEDS.stop - 1,
                      "a tuning seed: seeds from 1000 are for reported figures, never for training")


class GrowthSpec(BaseModel):
    """A growth run (``rplan grow``, or a build with ``enabled``)."""

    model_config = STRICT_CONFIG

    enabled: bool = Field(False, description="a build grows the parent after its validation (rplan grow always does)")
    parent: str = Field("radius", description="the plan that grows: a variant of this preset's latest plan set "
                                              "(radius, kmeans, ...) or PRESET:VARIANT, e.g. paper-sample:radius "
                                              "(the paper-size plan; built first when missing)")
    rule: Literal[GROWTH_RULES] = Field("success_gated", description="the growth rule (rplan.plan.growth)")
    cap: ranged(int, COUNTS) | None = Field(None, description=f"most states a filter holds, the plan's own "
                                            f"included ({NO_CAP}: no cap; unset: the rule's cap, "
                                            "rplan.plan.growth)")
    suites: list[Literal["unseen", "outside_map", "lattice"]] = Field(
        default_factory=lambda: ["unseen", "outside_map"], min_length=1,
        description="training suites, taking turns episode by episode")
    seed: ranged(int, TRAINING_SEED) = Field(0, description="training suite and episode seed (a tuning seed)")
    episodes: ranged(int, Bound(1, MAX_TRAINING_EPISODES, "a bounded run")) = Field(2000, description="training episodes")
    batch: ranged(int, COUNT) = Field(64, description="episodes per frozen snapshot of a batched rule (1: sequential)")
    block: ranged(int, COUNT) = Field(100, description="training episodes per point of the learning curve")
    workers: int = Field(2, ge=1, le=64, description="processes a batch is split over (results do not depend on it)")

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        """An unset ``cap`` is left out (TOML has no null), so a spec that does not set it keeps the
        hash and grown plan ids it had before the key existed."""
        d = handler(self)
        if d.get("cap", 0) is None:
            d.pop("cap")
        return d

    @field_validator("parent")
    @classmethod
    def _parent(cls, v: str) -> str:
        preset, _, variant = v.rpartition(":")
        if variant not in PARENT_VARIANTS:
            raise ValueError(f"{v!r}: the variant must be one of {', '.join(PARENT_VARIANTS)} (optionally PRESET:VARIANT)")
        if preset and preset not in preset_names():
            raise ValueError(f"{v!r}: no preset {preset!r} (presets: {', '.join(preset_names())})")
        return v

    def parent_ref(self, preset: str) -> tuple[str, str]:
        """(the parent's preset, its variant): ``preset`` when the parent names none."""
        p, _, variant = self.parent.rpartition(":")
        return p or preset, variant
