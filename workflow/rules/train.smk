# Stage: train BVI-Mamba on the pseudo-ground-truth pairs, composed on the fly from the
# manifest (needs dataset.smk, included before this file).
#   results/train/{model.pt, log.csv, summary.json}; checkpoints in results/train/checkpoints/.
# The checkpoints are not declared outputs on purpose: Snakemake deletes a job's outputs
# before rerunning it, and they are what an interrupted training resumes from (the rule
# resumes only a checkpoint written with the same train config and dataset).

TRAIN = config["train"]
# GPUs to ask a cluster executor for: only when the config names CUDA (auto uses one if present)
TRAIN_GPU = TRAIN["gpus"] if TRAIN["device"].startswith("cuda") else 0
# the weights a fine-tuning starts from: new shipped weights retrain
TRAIN_INIT = {}
if TRAIN["init"]:
    TRAIN_INIT["init"] = f"resources/weights/{TRAIN['preset']}.pt" if TRAIN["init"] == "shipped" else TRAIN["init"]


rule train:
    input:
        **DATASET_FILES,
        **TRAIN_INIT,
    output:
        model="results/train/model.pt",
        log_csv="results/train/log.csv",
        summary="results/train/summary.json",
    log:
        "results/logs/train/train.log",
    benchmark:
        "results/benchmarks/train.tsv"
    priority: CHAIN_PRIORITY
    conda:
        "../envs/marinesnow.yaml"
    threads: TRAIN["threads"]
    resources:
        mem_mb=TRAIN["mem_mb"],
        runtime=TRAIN["runtime"],
        gpu=TRAIN_GPU,
    params:
        # what TrainConfig.from_config reads (marinesnow train --config reads the same)
        doc={"train": TRAIN, "dataset": config["dataset"], "seed": config["seed"]},
        out_dir=lambda wc, output: os.path.dirname(output.model),
    script:
        "../scripts/train.py"


if HAS_DATASET:
    REPORT_SECTIONS["train"] = ["results/train/log.csv", "results/train/summary.json"]
    # which shipped weights the model started from (and their out-of-domain figures)
    _weights_json = f"resources/weights/{TRAIN['preset']}.json"
    if TRAIN["init"] == "shipped" or os.path.exists(_weights_json):
        REPORT_SECTIONS["weights"] = [_weights_json]
