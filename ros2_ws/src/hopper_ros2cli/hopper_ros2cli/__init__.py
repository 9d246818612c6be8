"""A minimal ros2 command for workspaces without ros2cli."""
