"""marinesnow: marine snow removal for underwater video with pseudo ground truth.

The package holds the pure, tested pieces of the pipeline; the Snakemake workflow
(`Snakefile`, `workflow/`) and the thin `scripts/` wire them together.
"""

__version__ = "0.1.0"
