# SLURM through submitit. Artifacts must live on a filesystem shared by all nodes
# (set LAGMEMO_ARTIFACTS=/shared/path/artifacts); keys and fcntl locks coordinate the jobs.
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
