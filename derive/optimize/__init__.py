"""Design optimisation: the sides a, b (and the radial range) that make the structure most
isotropic over its workspace, by IPOPT on the CasADi model: the problem (:mod:`.problem`), its
solve and checks (:mod:`.solve`) and what is written of it (:mod:`.report`)."""
