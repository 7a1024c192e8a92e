# Primary config of one soarbench job. The typed schema (soarbench.config.RunConfig, registered
# as run_schema) comes first, so every group below is checked for unknown keys and wrong types.
defaults:
  - run_schema
  - thermal: toroidal
  - airframe: sbxc
  - gp: tuned  # paper 3.1's last fitted round with the tuned noise (docs/tuning/fair_test.md)
  - agent: egp_full
  - experiment: paper
  - override hydra/launcher: joblib  # n_jobs -1: one job per core
  - _self_

seed: 0
runs_dir: runs

hydra:
  mode: MULTIRUN  # every launch is a sweep (one job or many): one layout for the run database
  job:
    name: train
    chdir: false
    env_set:  # one BLAS thread per job; the job also caps its thread pools with threadpoolctl
      OMP_NUM_THREADS: "1"
      OPENBLAS_NUM_THREADS: "1"
      MKL_NUM_THREADS: "1"
  # `soarbench train` replaces the sweep dir by one derived from the job list's config hashes, so
  # the same command finds the same folders; a job also looks its config hash up under runs_dir.
  sweep:
    dir: ${runs_dir}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  run:
    dir: ${runs_dir}/single/${now:%Y-%m-%d_%H-%M-%S}
