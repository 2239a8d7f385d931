"""Stage ``masks`` (workflow/rules/masks.smk): the exact temporal median (:mod:`.median`), static
patches (:mod:`.patches`), the snow masks M_t = I_t − I_med and their statistics (:mod:`.snow`),
``marinesnow masks`` (:mod:`.cli`)."""
