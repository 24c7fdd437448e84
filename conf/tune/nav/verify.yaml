# Dev-house navigation study of the frame rule's thresholds (the default verifier, nav.verify.rule=frame):
# which text_threshold / image_threshold the agent uses. Written down before it was run. Run: `make tune-nav`
# (python -m pipeline.eval.tune_nav). One verifier serves every method (the same agent and verification for
# all), so one setting is chosen for all of them, on the same dev houses and episodes, by the mean over
# `methods` of their SR (primary rule; the mean over houses of the per-house success rate). Ties go to the
# earlier configuration, i.e. to the default.
# The configurations are points of the verifier calibration (`make calibrate-verify`,
# benchmarks/results/verify_calibration.md): `current` = the thresholds in conf/nav/default.yaml when the
# study was written (the 2026-12-18 calibration, made with the sensor before the ladder's); `per-frame` =
# the per-frame balanced-accuracy optimum of the calibration with today's sensor; `scan-fpr-50` = the
# thresholds at which a scan at a wrong candidate passes with probability 0.5 in that calibration (object +
# text pooled; image: the embedding score). The earlier run of this study (2026-12-18, the earlier sensor,
# goals and scoring) kept the per-frame point over the stricter ones (mean SR 11.7 / 11.7 / 10.6 / 7.2).
# `per-frame-gated` (the per-frame point with nav.verify.frame_gate: only masks at the candidate count, and
# the stop goes to that object) was added after `current` had run and before the other three ran, under
# the same rule: in `current`'s LagMemo subtasks on dev houses 2 and 3, 4 of the 10 accepted right rank-1
# candidates ended at a wrong object the best mask of the scan pointed to.
# Planner settings are fixed by the task (and by the planner study, planner.yaml), not part of this study.
scene: eval_house
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
episodes: 1                # the first episode (20 subtasks) of each house: the 2-core time budget
methods: [lagmemo, vlmaps, frontier]
budget: 4
selection: highest mean SR over methods on the study houses; ties go to the earlier configuration
configs:
  - {name: current, overrides: []}
  - {name: per-frame, overrides: [nav.verify.text_threshold=0.148, nav.verify.image_threshold=0.56]}
  - {name: scan-fpr-50, overrides: [nav.verify.text_threshold=0.1859, nav.verify.image_threshold=0.5802]}
  - {name: per-frame-gated, overrides: [nav.verify.frame_gate=true, nav.verify.text_threshold=0.148, nav.verify.image_threshold=0.56]}
