"""Linear analysis, never a simulation: exact ZOH and the linear twin, modal cuts, the closed loops over the grid, margins, noise torque, FEM against MuJoCo, controllers as objects."""
