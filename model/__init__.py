"""The neutral model: robot parameters, scenarios, reference trajectories and the TOML reader.
It imports nothing else of the project; every other package builds on it."""
