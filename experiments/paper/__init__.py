"""The paper's results reproduced (`make paper`): the run, Table 1's numbers, the random-robots
sweep, the figures and report.md."""
