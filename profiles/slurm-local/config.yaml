# The one-machine test cluster of tools/slurm-local.sh (one node with 2 CPUs, partition `main`,
# account `marinesnow`), given after profiles/slurm:
#   tools/slurm-local.sh up
#   snakemake --profile profiles/slurm --profile profiles/slurm-local results/report.html
# A later profile replaces whole top-level keys of an earlier one: these resources replace
# profiles/slurm's paper-scale ones (16 CPUs and 64 GB for train fit no 2-CPU node; SLURM
# rejects such a job), the rest of profiles/slurm holds.
slurm-init-seconds-before-status-checks: 5   # short jobs: first sacct query after 5 s, not 40
default-resources:
  slurm_account: marinesnow
  slurm_partition: main
  mem_mb: 2000
  runtime: 30
  cpus_per_task: 1
set-resources:
  train:
    # train.gpus: 2 with train.device: cpu runs two torchrun ranks (gloo) in this one allocation
    cpus_per_task: 2
