# Used automatically by `snakemake` in this repository (workflow-specific default profile).
cores: 2
printshellcmds: true
show-failed-logs: true
rerun-incomplete: true
keep-going: false
