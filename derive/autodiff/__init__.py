"""The model's kernels as differentiable CasADi functions (:mod:`.sx`)."""
