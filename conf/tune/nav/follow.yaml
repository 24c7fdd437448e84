# Dev-house navigation study of how the planner follows its path (nav.planner.lookahead_m and turn_tol_deg,
# both fixed a priori so far). Written down before it was run. Run: `make tune-nav ARGS=study=follow`.
# Why: in the collision-mark study's default runs (benchmarks/results/tune_nav_unstick.md) the step budget
# ended 10 of LagMemo's 60 dev subtasks and 21 of VLMaps-guided's while they were still driving to their
# candidates, and 40 % of the steps spent driving were turns: 1912 turns against 2665 forward moves for
# LagMemo, 905 of the turns undoing the one before. The ring aim point 0.2-0.25 m out turns the 8-neighbour
# descent path's steps into heading noise, and with 30-deg turns and a 15-deg tolerance the agent turns back
# and forth.
# lookahead-0.5 / -1.0: aim at the farthest cell of the descent path within 0.5 / 1.0 m that is in straight
# sight on the planning map (pipeline/nav/planner.py FMMPlanner.lookahead_goal); tol-20: the ring aim, and
# turn only while the heading error exceeds 20 deg (a priori: two thirds of a turn).
# The planner is the agent's, shared by every method, so every method runs each configuration;
# lagmemo_noverify rides along as the reference that does not verify. Same houses, episodes and selection rule
# as verify.yaml; ties go to the earlier configuration, i.e. to the default (the ring, 15 deg).
scene: eval_house
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
episodes: 1
methods: [lagmemo, vlmaps, frontier, lagmemo_noverify]
budget: 4
selection: highest mean SR over methods on the study houses; ties go to the earlier configuration
configs:
  - {name: ring, overrides: []}
  - {name: lookahead-0.5, overrides: [nav.planner.lookahead_m=0.5]}
  - {name: lookahead-1.0, overrides: [nav.planner.lookahead_m=1.0]}
  - {name: tol-20, overrides: [nav.planner.turn_tol_deg=20.0]}
