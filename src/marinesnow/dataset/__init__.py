"""Stage ``dataset`` (workflow/rules/dataset.smk): the seeded composition I_snow = I_GT(x+Δx, y+Δy) + M_t
(:mod:`.compose`), the manifest (:mod:`.manifest`), memory-mapped frame stores (:mod:`.store`),
the torch pair Dataset (:mod:`.pairs`), ``marinesnow materialize`` (:mod:`.cli`)."""
