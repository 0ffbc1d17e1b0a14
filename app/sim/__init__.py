"""The simulated vehicle: the headless flight (step by step and compiled) and mocap-sim's vehicle on zenoh."""
