# Stage: train BVI-Mamba on the pseudo-ground-truth pairs, composed on the fly from the
# manifest (needs dataset.smk, included before this file).
#   results/train/{model.pt, log.csv, summary.json}; checkpoints in results/train/checkpoints/.
# The checkpoints are not declared outputs on purpose: Snakemake deletes a job's outputs
# before rerunning it, and they are what an interrupted training resumes from (the rule
# resumes only a checkpoint written with the same train config and dataset).

TRAIN = config["train"]
# GPUs to ask a cluster executor for: only when the config names CUDA (auto uses one if present)
TRAIN_GPU = TRAIN["gpus"] if TRAIN["device"].startswith("cuda") else 0


rule train:
    input:
        **DATASET_FILES,
    output:
        model="results/train/model.pt",
        log_csv="results/train/log.csv",
        summary="results/train/summary.json",
    params:
        # what TrainConfig.from_config reads (marinesnow train --config reads the same)
        doc={"train": TRAIN, "dataset": config["dataset"], "seed": config["seed"]},
        out_dir="results/train",
    log:
        "results/logs/train/train.log",
    benchmark:
        "results/benchmarks/train.tsv",
    threads: TRAIN["threads"]
    resources:
        mem_mb=TRAIN["mem_mb"],
        runtime=TRAIN["runtime"],
        gpu=TRAIN_GPU,
    script:
        "../scripts/train.py"


if HAS_DATASET:
    REPORT_SECTIONS["train"] = ["results/train/log.csv", "results/train/summary.json"]
    REPORT_SECTIONS["weights"] = [f"resources/weights/{config['train'].get('preset', 'tiny')}.json"]
