"""Facts shared by every hopper package: robot parameters, state layout, topic names."""
