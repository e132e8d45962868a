"""The firmware on a real 8-bit core: the 8052 build (firmware/mcs51/) run under ucsim's s51, its
real-time bridge to a pty and its cycle counts."""
