"""PyBullet simulator of the single-leg hopper and its 100 Hz node."""
