"""The control laws and the controllers built on them; no I/O."""
