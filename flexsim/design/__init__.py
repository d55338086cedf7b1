"""Controller design for the arm: the paper's weighted plant and LMI designs, the collocated and strain structures, robust designs over the model set, LQG, the method entries."""
