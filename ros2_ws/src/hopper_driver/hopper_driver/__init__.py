"""CAN driver for the real hopper and its CAN-level emulation."""
