"""The simulated hydraulic rig: the machine when there is none, on the same CAN messages."""
