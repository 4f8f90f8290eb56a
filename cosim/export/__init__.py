"""Exports of the closed loop for other tools: the discrete controller as FMUs (FMI 2.0 and 3.0,
built from C on the plant's FMI plumbing), and a driver that runs such an FMU in the project's
master."""
