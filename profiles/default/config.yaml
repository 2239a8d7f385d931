# Used automatically by `snakemake` in this repository (workflow-specific default profile).
# `jobs`, not `cores`: for local execution Snakemake reads -jN/--jobs N as the core budget, but
# when it is given both (this profile's `cores` beside the -j2 of `make report`) it treats the
# run like a cluster's and stops counting threads: measured with snakemake 9.27.1, a `cores: 2`
# here ran the 2-thread train and metrics jobs side by side on 2 cores (4 threads; the demo's
# train job took 391 s instead of ~200). So give the budget as -jN on the command line (or
# nothing: 2), never as --cores beside this key; tests/workflow/test_profile.py checks it.
jobs: 2
printshellcmds: true
show-failed-logs: true
rerun-incomplete: true
keep-going: false
