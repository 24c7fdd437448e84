# Dev-house navigation study of the on-site verifier: which verify thresholds the
# agent uses. Written down before it was run. Run: `make tune-nav` (python -m pipeline.eval.tune_nav).
# One verifier serves every method (the same agent and verification for all), so one setting is chosen
# for all of them, on the same dev houses and episodes, by the mean over `methods` of their SR (the mean
# over houses of the per-house success rate). Ties go to the earlier configuration, i.e. to the default.
# The settings are points of the scan-level calibration (`make calibrate-verify`,
# benchmarks/results/verify_calibration.md, "Scan level"): the thresholds at which a scan at a wrong
# candidate passes with probability ~0.75 (today's per-frame balanced-accuracy thresholds), 0.5, 0.25,
# and the scan balanced-accuracy optimum (which rejects almost every scan).
# Planner settings are fixed by the task (and by the planner study, planner.yaml), not part of this study.
scene: eval_house
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
episodes: 1                # the first episode (20 subtasks) of each house: the 2-core time budget
methods: [lagmemo, vlmaps, frontier]
budget: 4
selection: highest mean SR over methods on the study houses; ties go to the earlier configuration
configs:
  - {name: per-frame, overrides: []}
  - {name: scan-fpr-50, overrides: [nav.verify.text_threshold=0.2003, nav.verify.image_threshold=0.5928]}
  - {name: scan-fpr-25, overrides: [nav.verify.text_threshold=0.2638, nav.verify.image_threshold=0.6330]}
  - {name: scan-balanced, overrides: [nav.verify.text_threshold=0.4119, nav.verify.image_threshold=0.7024]}
