"""What the generated kernels are used for beside the machine: manipulability and workspace
sweeps, the figures, the CLDK simulation, tool-path replays, the 3-D drawing of the machine and
every real direct-kinematics solution by elimination."""
