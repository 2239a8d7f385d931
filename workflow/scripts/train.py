"""Rule `train`: BVI-Mamba on the pair dataset (see workflow/rules/train.smk)."""
from marinesnow import logs
from marinesnow.train.pipeline import train_rule

with logs.rule(snakemake) as log:
    s = train_rule(snakemake.input.summary, snakemake.params.out_dir, dict(snakemake.params.doc),
                   threads=snakemake.threads)
    log.info("%s: %d steps in %.0f s; test split PSNR %s dB vs snowy input %s dB", snakemake.output.model,
             s["steps"], s["train_seconds"], f"{s['val_psnr']:.2f}" if "val_psnr" in s else "-",
             f"{s['input_psnr']:.2f}" if "input_psnr" in s else "-")
