"""The navigation stack as a library object: what a robot runs, with no simulator or harness in it."""
