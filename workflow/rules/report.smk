# The report: one self-contained page from the outputs of every stage (included last,
# after every stage has registered its inputs in REPORT_SECTIONS).


rule report:
    input:
        **REPORT_SECTIONS,
        config_hash=config_stamp(),
    output:
        "results/report.html",
    log:
        "results/logs/report.log",
    conda:
        "../envs/marinesnow.yaml"
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        sections=list(REPORT_SECTIONS),
        report=config["report"],
        config=config,
    script:
        "../scripts/report.py"
