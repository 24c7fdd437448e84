# Dev-house navigation study of forgetting the collision marks when no path is left
# (nav.map.forget_collisions): when the planner finds no path even on the relaxed map, or frontier search no
# reachable frontier, drop the marks that blocked forward moves left on the map and plan again (once per
# drive / search). Written down before it was run. Run: `make tune-nav ARGS=study=unstick`.
# Why: in the frame-return study's runs (benchmarks/results/tune_nav_return.md) LagMemo on dev house 3 ended
# subtask 6 in a pocket that its collision marks had walled in (411 cells reachable on the planning map with
# the marks, 50490 without them); the 13 subtasks after it ended at once with every candidate unreachable
# and no frontier (no_frontier, 0 steps).
# The marks belong to the agent every method shares, so the option applies to all methods alike;
# lagmemo_noverify rides along as the reference that does not verify (the verification gain on dev houses).
# Same houses, episodes and selection rule as verify.yaml; ties go to the earlier configuration, i.e. to the
# default (keep the marks).
scene: eval_house
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
episodes: 1
methods: [lagmemo, vlmaps, frontier, lagmemo_noverify]
budget: 2
selection: highest mean SR over methods on the study houses; ties go to the earlier configuration
configs:
  - {name: keep-marks, overrides: []}
  - {name: forget-marks, overrides: [nav.map.forget_collisions=true]}
