"""Execution in Drake: the simulated world and its perturbations, the contact geometry of a plan,
and the feedback handed to the simulator (TVLQR, MPC)."""
