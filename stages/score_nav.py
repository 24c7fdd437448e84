"""Stage `score_nav`: SR / SPL per method and modality, failure types, report and pictures.

Thin: the scoring (view points, the footprint distance, the three success rules, SPL, failure type)
lives in pipeline/nav/score.py;
this stage is the only reader of ground truth for navigation (goal instances, the house's
navigability and geometry through the simulator).
"""

from __future__ import annotations

from pipeline.runner import StageContext, StageSpec

SPEC = StageSpec(name="score_nav", version=2, inputs=("navigate", "goals", "explore"),
                 config=("nav", "scene", "explore"), ignore=("nav.calibrate",))


def preflight(cfg) -> None:
    from pipeline.nav.config import validate_nav

    validate_nav(cfg.nav)


def run(ctx: StageContext) -> dict:
    from pipeline.nav.run import score_nav

    return score_nav(ctx)
