# Run the workflow on a SLURM cluster (snakemake-executor-plugin-slurm):
#   snakemake --profile profiles/slurm --configfile config/paper.yaml results/report.html
# Per-rule resources (memory, runtime, GPUs) are declared in workflow/rules/*.smk; the
# overrides here give the heavy stages room at paper scale. GPUs come from the config, not
# from here: `train` asks for train.gpus GPUs when train.device is cuda, `enhance` for one
# GPU per model method whose device is cuda (the plugin turns the `gpu` resource into
# --gpus=N; do not also set `gres: gpu:N`, which would ask twice).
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
    # slurm_partition: "gpu"          # where your cluster keeps its GPUs
    mem_mb: 64000
    runtime: 2880
    cpus_per_task: 16
  enhance:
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
