"""Stage ``train`` (workflow/rules/train.smk): the recipe (:mod:`.config`), the loop
(:mod:`.loop`), ``log.csv`` (:mod:`.log`), what a run keeps across a restart (:mod:`.state`),
DDP (:mod:`.ddp`), the pipeline's rule (:mod:`.pipeline`) and ``marinesnow train`` (:mod:`.cli`).

Nothing is imported here, so that reading a training log does not load torch.
"""
