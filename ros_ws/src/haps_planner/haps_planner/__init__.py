"""Algorithm 1 of the paper (SCA for P5/P7, finite search over N), an exact reference solver and the planner node."""
