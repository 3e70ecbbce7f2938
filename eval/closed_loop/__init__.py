"""The closed-loop harness: experiment files, episodes in the simulator, sweeps into a result store, and the
Gymnasium environment on the same episodes and ending rules."""
