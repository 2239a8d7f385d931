# Run the workflow on a SLURM cluster (snakemake-executor-plugin-slurm):
#   snakemake --profile profiles/slurm --configfile config/paper.yaml results/report.html
# Per-rule resources (memory, runtime, GPUs) are declared in workflow/rules/*.smk; the
# overrides here give the GPU stages a GPU and the heavy stages room at paper scale.
executor: slurm
jobs: 100
latency-wait: 60
retries: 1
printshellcmds: true
show-failed-logs: true
rerun-incomplete: true
default-resources:
  # slurm_account: "your-account"     # set these for your cluster
  # slurm_partition: "cpu"
  mem_mb: 8000
  runtime: 120
  cpus_per_task: 4
set-resources:
  train:
    slurm_partition: "gpu"
    gres: "gpu:1"
    mem_mb: 64000
    runtime: 2880
    cpus_per_task: 16
  enhance:
    slurm_partition: "gpu"
    gres: "gpu:1"
    mem_mb: 32000
    runtime: 600
    cpus_per_task: 8
  metrics:
    mem_mb: 32000
    runtime: 600
    cpus_per_task: 8
  masks:
    mem_mb: 16000
    runtime: 240
