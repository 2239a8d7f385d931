"""Rule `dvc_views`: the figures `dvc metrics` reads and the per-frame tables `dvc plots` draws
(see workflow/rules/phases.smk)."""
import csv
import json
from pathlib import Path

from marinesnow import logs
from marinesnow.outputs import atomic_output

with logs.rule(snakemake) as log:
    rows = json.loads(Path(snakemake.input.summary).read_text())["rows"]
    figures = {f"{r['sequence']}/{r['method']}": {k: r[k] for k in snakemake.params.figures if r.get(k) is not None}
               for r in rows}
    with atomic_output(snakemake.output.metrics) as tmp:
        tmp.write_text(json.dumps(figures, indent=1, sort_keys=True) + "\n")
    tables = 0
    for plot, column in snakemake.params.columns.items():
        for sequence in snakemake.params.sequences:
            with atomic_output(f"results/dvc/plots/{plot}/{sequence}.csv") as tmp, open(tmp, "w", newline="") as out:
                w = csv.writer(out)
                w.writerow(["frame", "method", column])
                for method in snakemake.params.methods:
                    if not Path(f"results/metrics/{method}/{sequence}/frames.csv").exists():
                        continue  # 'clean' where the sequence has no clean twin
                    with open(f"results/metrics/{method}/{sequence}/frames.csv", newline="") as f:
                        w.writerows([r["frame"], method, r[column]] for r in csv.DictReader(f) if r[column])
            tables += 1
    log.info("%d rows of figures, %d plot tables", len(figures), tables)
