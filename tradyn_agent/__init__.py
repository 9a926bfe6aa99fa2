"""tradyn_agent: the TRADYN dynamics model, its training, and MPC planning."""
