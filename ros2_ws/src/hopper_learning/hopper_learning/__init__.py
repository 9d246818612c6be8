"""Dynamics learning, iLQR and policy distillation from recorded bags."""
