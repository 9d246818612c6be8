# The floor under the rail.

float64 floor_height  # height of the floor where the rail meets it [m]
float64 slope         # floor inclination about the axis normal to the leg's plane [rad]
