"""The arm as a model: the spec and its rig, the FEM, the MJCF chain, MuJoCo's arm, its sensors."""
