"""The paper: its printed equations transcribed as they stand (:mod:`.equations`), each set against
the model (:mod:`.check`), and Table I recomputed with the generated kernels (:mod:`.table1`)."""
