# Stage 0: render the synthetic recordings (the embedded demo) with their ground truth.
#   {simulate.out_dir}/{name}/{video.mkv, video.mp4, clean.mkv, clean.mp4, poses.txt, intrinsics.json, depth.npz,
#   snow.npz, meta.json}; one job per recording, run when a later rule asks for its files.

import re

SIM = config.get("simulate") or {}
SIM_DIR = SIM.get("out_dir", "resources/demo")
SIM_RECORDINGS = SIM.get("recordings") or {}
SIM_FILES = [
    "video.mkv",
    "video.mp4",
    "clean.mkv",
    "clean.mp4",
    "poses.txt",
    "intrinsics.json",
    "depth.npz",
    "snow.npz",
    "meta.json",
]

# the H.264 deliveries beside their lossless masters
SIM_OUTPUT_NAMES = {"video.mp4": "delivered", "clean.mp4": "clean_delivered"}


rule simulate:
    output:
        **{SIM_OUTPUT_NAMES.get(f, f.split(".")[0]): f"{SIM_DIR}/{{sim}}/{f}" for f in SIM_FILES},
    log:
        "results/logs/simulate/{sim}.log",
    benchmark:
        "results/benchmarks/simulate/{sim}.tsv"
    wildcard_constraints:
        sim="|".join(map(re.escape, SIM_RECORDINGS)) or "NO_RECORDINGS",
    # the longest recording first: it is the critical path of the demo's first minute
    priority: lambda wc: int(10 * float(SIM_RECORDINGS.get(wc.sim, {}).get("duration_s", 10)))
    conda:
        "../envs/marinesnow.yaml"
    threads: 1
    resources:
        mem_mb=3000,
        runtime=30,
    params:
        spec=sim_spec,  # every key: a change reruns the recording
        name=lambda wc: wc.sim,
    script:
        "../scripts/simulate.py"
