# SLURM through submitit. Artifacts must live on a filesystem shared by all nodes
# (export LAGMEMO_ARTIFACTS=/shared/path/artifacts before submitting; jobs inherit the environment);
# keys and per-key flock locks coordinate the jobs (what the filesystem must support, and what a dead
# node leaves behind: docs/architecture.md "Cluster runs and the cache on shared filesystems").
# Set per site: partition (and account / qos / additional_parameters), timeout_min, cpus_per_task
# with runtime.torch_threads=<the same>, mem_gb, gpus_per_node (0 on CPU-only partitions).
# The same code path on one machine: hydra/launcher=cluster_local (tests/foundation/test_slow_e2e.py).
defaults:
  - submitit_slurm
timeout_min: 120
cpus_per_task: 8
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
nodes: 1
partition: null
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
