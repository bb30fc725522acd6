"""The machine's dynamics: the bodies' inertial data (:mod:`.data`, read by derive.geometry) and the
SymPy derivation of the inverse and forward dynamics (:mod:`.model`), which derive.kernels prints.

This package's ``__init__`` imports nothing: derive.geometry imports :mod:`.data`, and the model
imports the geometry."""
