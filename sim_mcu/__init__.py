"""Emulated PIC16F877 running the real firmware, its peripherals, the pty bridge and the plants."""
