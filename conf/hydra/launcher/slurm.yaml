# @package hydra.launcher
# A Slurm cluster through submitit (docs/launchers.md): one job per override combination, one
# CPU and one torch/BLAS thread each (hydra.job.env_set), submitted as one job array.
# `wmcdt train -m experiment=... hydra/launcher=slurm hydra.launcher.partition=cpu`
defaults:
  - submitit_slurm
partition: null             # your cluster's partition (required on most clusters)
timeout_min: 1440           # per job; a killed job resumes from its checkpoint when resubmitted
cpus_per_task: 1
gpus_per_node: 0            # the CPU presets need none; a CUDA build of torch would use one
tasks_per_node: 1
mem_gb: 8                   # one training process: about 1-3 GB (docs/performance.md)
nodes: 1
array_parallelism: 64       # jobs of the array running at once
max_num_timeout: 3          # requeue a job up to 3 times when it hits timeout_min
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
