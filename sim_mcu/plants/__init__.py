"""The simulated robots the emulated MCU drives: the plant interface, the registry that builds one
by name, the paper's analytic model and the pymunk rigid body, and their C parts (csrc/)."""
