"""The SymPy model, the one source of truth: the parallel structure derived from the geometry
(:mod:`.parallel`) and the zero test that decides identities on its expressions (:mod:`.algebra`).
The whole machine's wrist and tool extend it in :mod:`derive.machine`."""
