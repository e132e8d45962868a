"""PC side: robot and scenario parameters, the serial link to the MCU, and the probe tool (the
conformance suite is protocol/conformance.py). The paper's controller and its 16 ms loop will
live here too."""
