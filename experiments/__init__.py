"""The experiments, above host and sim_mcu: in-process simulation, the batch engine and the
paper's results (`make paper`)."""
