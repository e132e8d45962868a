"""The interrupt on a cycle-exact PIC16F877: firmware/pic/isr.asm assembled with gpasm and run
under gpsim, which counts its cycles per path."""
