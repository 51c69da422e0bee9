"""The LEGO EV3 as the hardware has it, shared by the simulator and the link to a real robot."""
