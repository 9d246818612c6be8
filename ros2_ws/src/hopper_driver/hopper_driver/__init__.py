"""CAN driver for the real hopper (the emulated robot is the hopper_emulator package)."""
