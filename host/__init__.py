"""PC side: the control laws (host/control/) and the 16 ms loop that runs them over the serial
link, with its outputs and the open-loop probe."""
