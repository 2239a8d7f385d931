"""Stage ``enhance`` (workflow/rules/enhance.smk): the method interface (:mod:`.method`), the
registry of kinds and their settings (:mod:`.registry`), classical baselines
(:mod:`.baselines`), pure tiling (:mod:`.tiling`), the streaming model (:mod:`.model`), whole
videos (:mod:`.sequence`), ``marinesnow enhance`` (:mod:`.cli`)."""
