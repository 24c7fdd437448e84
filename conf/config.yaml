# Top-level config. Groups: scene, explore, perception, recon, memory, baseline, localize, eval, nav;
# profile=fast selects every group's fast option (conf/profile/).
# The schema (pipeline/config.py) makes unknown keys an error.
defaults:
  - base_config
  - explore: default
  - perception: default
  - recon: default
  - memory: default
  - baseline: default
  - localize: default
  - eval: default
  - nav: default
  - scene: demo
  - profile: null          # a preset over several groups: profile=fast
  - override hydra/job_logging: pipeline   # a full disk never breaks logging (pipeline/logfile.py)
  - _self_

stage: score
command: run

hydra:
  help:
    # python -m pipeline --help: commands, stages, config groups, scenes (pipeline/catalog.py)
    template: ${lagmemo_help:}
  run:
    dir: ${lagmemo_hydra_dir:${paths.artifacts},runs}
  sweep:
    # per process (<date>/<time with microseconds>-<pid>): two sweeps started in the same second never share one
    dir: ${lagmemo_hydra_dir:${paths.artifacts},sweeps}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  callbacks:
    sweep_summary:
      _target_: pipeline.sweep.SweepSummary
