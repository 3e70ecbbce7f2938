"""The closed-loop harness: experiment files, episodes in the simulator, sweeps into a result store, and the
Gymnasium environment on the same episodes and ending rules."""

# The executors `--executor` offers (executors.py runs them); here so that the CLI can list them without
# importing the harness, and torch with it, at every command's start.
EXECUTORS = ("local", "ray")
