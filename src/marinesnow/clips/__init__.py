"""Stage ``clips`` (workflow/rules/clips.smk): video I/O on PyAV (:mod:`.video`), timecodes
(:mod:`.timecode`), frame-exact lossless clip extraction (:mod:`.extract`), ``marinesnow
extract`` and ``probe`` (:mod:`.cli`)."""
