# Dev-house navigation study of the planner's clearance: planner settings come from dev houses, never
# from test houses. Written down before it was run. Run: `make tune-nav ARGS=study=planner`.
# The task fixes the ring (4-5 cells), the turn tolerance (15 deg) and the step limit (200); what it
# leaves open and what the test evaluation's navigation failures point at (door frames: 1.5 collisions a
# subtask) is the clearance the planner keeps: obstacles are dilated by the base radius + plan_margin_m.
# Same houses, episodes, methods and selection rule as verify.yaml; ties go to the default.
scene: eval_house
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
episodes: 1
methods: [lagmemo, vlmaps, frontier]
budget: 3
selection: highest mean SR over methods on the study houses; ties go to the earlier configuration
# Run 2026-12-18: margin-0cm was selected (mean SR 13.3 vs 11.7 for the then default margin-5cm) and became
# the default (nav.map.plan_margin_m=0.0), so margin-5cm now pins 0.05 and margin-0cm has no overrides;
# every configuration means what it meant in the run.
configs:
  - {name: margin-5cm, overrides: [nav.map.plan_margin_m=0.05]}
  - {name: margin-0cm, overrides: []}
  - {name: margin-10cm, overrides: [nav.map.plan_margin_m=0.10]}
