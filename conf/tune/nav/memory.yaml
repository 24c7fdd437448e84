# Dev-house navigation study of the memory's rank in the frame rule's decision (nav.verify.frame_rank_step):
# at the candidate of memory rank k the modality's threshold rises by (k - 1) x the step, so a candidate the
# memory ranks low needs a clearer view to pass. Written down before it was run. Run:
# `make tune-nav ARGS=study=memory`.
# Why: the frame rule decides on the scan alone; the memory is not used once the agent is on site. On the
# on-site study's dev visits (benchmarks/results/onsite_study.parquet, the ungated scan score of each visited
# candidate) a rank penalty in units of the modality's score spread (sd: object 0.068, image 0.118, text 0.056)
# separates right from wrong candidates better for object goals (AUC 0.596 without, 0.633 at 0.25 sd per rank,
# 0.657 at 0.5 sd) and image goals (0.665, 0.693, 0.690), and worse for text goals (0.652, 0.638, 0.619):
# text goals get no step. Both memory methods use the frame rule and rank their candidates, so the step
# applies to both alike; frontier and lagmemo_noverify cannot change and ride along as references.
# Same houses, episodes, methods and selection rule as follow.yaml; ties go to the earlier configuration,
# i.e. to the default (no-step).
scene: eval_house
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
episodes: 1
methods: [lagmemo, vlmaps, frontier, lagmemo_noverify]
budget: 3
selection: highest mean SR over methods on the study houses; ties go to the earlier configuration
configs:
  - {name: no-step, overrides: []}
  - {name: rank-0.25sd, overrides: [nav.verify.frame_rank_step.object=0.017, nav.verify.frame_rank_step.image=0.03]}
  - {name: rank-0.5sd, overrides: [nav.verify.frame_rank_step.object=0.034, nav.verify.frame_rank_step.image=0.06]}
