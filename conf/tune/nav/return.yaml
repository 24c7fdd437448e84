# Dev-house navigation study of the frame rule's return to the best visited candidate
# (nav.verify.frame_return): when no gated scan passed at any candidate, go back to the candidate whose best
# gated mask scored highest, walk to that object and STOP (outcome best_visited), instead of frontier search;
# only when that score lies within frame_floor_margin (cosine) below the modality's threshold. Written down
# before it was run. Run: `make tune-nav ARGS=study=return`.
# Why: in the threshold study's selected configuration (per-frame-gated, benchmarks/results/tune_nav_verify.md)
# 10 of LagMemo's 60 dev subtasks and 10 of VLMaps-guided's ended as navigation failures, most of them a
# frontier search that spent the budget after every candidate had been rejected, while the frontier
# method alone finds 6.7 % of the goals.
# Both memory methods use the frame rule, so the option applies to both alike; the frontier method has no
# candidates (nothing to return to: its runs cannot change) but is run as in every study (the same methods,
# houses, episodes and selection rule as verify.yaml); ties go to the earlier configuration, i.e. to the
# default (no return).
# return-near: the floor margin 0.05 (a priori: about a third of the object / text threshold);
# return-always: any rejected candidate with a gated mask (margin 1.0 exceeds every cosine gap).
scene: eval_house
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
episodes: 1
methods: [lagmemo, vlmaps, frontier]
budget: 3
selection: highest mean SR over methods on the study houses; ties go to the earlier configuration
configs:
  - {name: no-return, overrides: []}
  - {name: return-near, overrides: [nav.verify.frame_return=true, nav.verify.frame_floor_margin=0.05]}
  - {name: return-always, overrides: [nav.verify.frame_return=true, nav.verify.frame_floor_margin=1.0]}
