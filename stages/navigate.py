"""Stage `navigate`: memory-guided multi-goal navigation of every method on the goal set's episodes.

Thin: candidates come from localize's ``predictions.parquet`` (per method, rank order), query
embeddings from its ``goal_embeddings.parquet``, the start map from explore's depth frames and poses;
the algorithms live in pipeline/nav/. Each episode starts at a seeded random navigable pose
(``nav.start_seed``; drawn on the simulator's true navigable grid, as Habitat samples its navmesh:
experiment setup, the same for every method). Writes ``subtasks.parquet`` (one row per method and
subtask: episode start pose, steps, path, start / stop pose, outcome, whether the agent issued STOP,
candidates tried / scanned / rejected), ``steps.parquet`` (every action) and attrs (methods, which of
them read ground truth, the episode start poses, planner timings). Success and SPL are computed by
``score_nav`` (the only reader of ground truth besides the two oracles' candidates).
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import UserError
from pipeline.runner import StageContext, StageSpec

SPEC = StageSpec(name="navigate", version=2, inputs=("explore", "goals", "localize"),
                 config=("nav", "scene", "explore", "perception"),
                 ignore=("nav.plot_subtasks", "nav.success_m", "nav.success_strict_m", "nav.success_lenient_m", "nav.view_radius_m",
                         "nav.view_samples", "nav.indexing_m", "nav.calibrate"))


def preflight(cfg) -> None:
    """Before any stage runs: known methods and valid navigation values; a simulator for the scene."""
    from pipeline.nav.config import validate_nav

    validate_nav(cfg.nav)
    if cfg.scene.kind != "procedural":
        raise UserError(f"scene {cfg.scene.name}: navigation needs a simulator; only procedural scenes have one "
                        "(a Habitat adapter for GOAT-Core scenes is not written yet, see pipeline/nav/sim.py)")


def run(ctx: StageContext) -> dict:
    from pipeline.nav.run import navigate

    goals = ctx.inputs["goals"]
    if int(goals.attrs.get("n_goals", 1)) == 0:      # config validation refuses n_episodes=0; a set can still be empty
        raise UserError(f"scene {ctx.scene}: the goal set {goals.path} has no goals, so there is nothing to navigate; "
                        "check scene.goals (n_episodes, subtasks_per_episode) or the scene's query folder")
    return navigate(ctx)
