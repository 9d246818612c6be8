"""The hopper emulated at the CAN level: BLMC board, encoders, rail height ADC and OptoForce on hopper_sim's physics."""
