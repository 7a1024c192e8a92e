# SLURM through submitit: one CPU per job (one BLAS thread), resumable on requeue.
defaults:
  - submitit_slurm

timeout_min: 720
cpus_per_task: 1
tasks_per_node: 1
mem_gb: 4
max_num_timeout: 3  # a requeued job resumes from its last checkpoint (a GP run: its last finished episode)
setup:
  - export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
