"""The machine's envelope for a controller: each joint's range over the workspace, a home pose
away from the singularities and an axis box that every orientation reaches, computed once from
the geometry's generated kernels (:mod:`.parallel` for the 3-dof machine, :mod:`.whole` for a
wrist, a head or a rigid tool).  The LinuxCNC backend reads it into its configuration.
:mod:`.box_proof` proves, over the same workspace box, which checks of each lowered kernel always
pass there (the C kernels' box paths)."""
