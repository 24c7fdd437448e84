# Dev-house navigation study of the on-site verification rule: the object-hypothesis verifier (today's
# default, its settings from `make study-verify`) against the frame rule (the best mask of a 12 x 30 deg
# scan, its thresholds from `make calibrate-verify`). Written down before it was run. Run:
# `make tune-nav ARGS=study=onsite`. One verifier serves every method, so one rule is chosen for all of
# them, on the same dev houses, episodes and start poses, by the mean over `methods` of their SR (primary
# rule: STOP within 1.0 m of the target's footprint). lagmemo_noverify does not verify: it is the
# reference for the verification gain and the same in both configurations. Ties go to the earlier
# configuration, i.e. to the default. Run 2026-12-22 (the ladder's sensor, today's goals, the on-site study's
# settings of that day): `frame` was selected (mean SR 17.5 vs 16.2) and is the default now, so `hypothesis`
# names its rule; each configuration means what it meant in the run. That run's hypothesis agent issued
# STOP in only 22 % of its subtasks (the 200-step budget ran out on the way to the next candidate), so
# a third configuration was added afterwards, before its run, under the same rule: `hypothesis-return`,
# the hypothesis rule with the budget return (walk back to the best object seen and STOP). Its run
# (2026-12-22, all three configurations): frame 17.5, hypothesis 16.2, hypothesis-return 14.6 mean SR.
scene: eval_house
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
episodes: 1                # the first episode (20 subtasks) of each house: the 2-core time budget
methods: [lagmemo, vlmaps, frontier, lagmemo_noverify]
budget: 3
selection: highest mean SR over methods on the study houses; ties go to the earlier configuration
configs:
  - {name: hypothesis, overrides: [nav.verify.rule=hypothesis]}
  - {name: frame, overrides: []}
  - {name: hypothesis-return, overrides: [nav.verify.rule=hypothesis, nav.verify.budget_return=true]}
