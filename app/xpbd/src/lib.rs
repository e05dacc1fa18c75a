//! Small XPBD solvers for the simulator's deformables and a topological knot check.
