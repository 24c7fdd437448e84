# The cluster launcher's code path (submitit: pickled task function and config, one process per job, the
# sweep dir's .submitit folder) on this machine, through submitit's local executor instead of SLURM.
# Used by the slow test tests/foundation/test_slow_e2e.py; handy to check a sweep before sending it to a cluster.
# Give each job cores / jobs threads: runtime.torch_threads=<n>.
defaults:
  - submitit_local
timeout_min: 60
cpus_per_task: 1
gpus_per_node: 0
tasks_per_node: 1
mem_gb: 8
nodes: 1
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
