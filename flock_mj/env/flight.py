"""The flight-state layout shared by the physics, the kernels and the task: one definition."""

HEADING, SPEED, ARRIVED_FLAG, CRASHED_FLAG = range(4)
"""Columns of the (K, 4) flight state held in mjData.userdata: heading (rad from the x axis),
speed (m/s), and the arrived and crashed flags (1.0 once set, never cleared in an episode)."""
FLIGHT_COLUMNS = 4

FLYING, ARRIVED, HIT_WALL, HIT_UAV = 0, 1, 2, 3
"""Values of the per-step outcome (`kind`) the kernels write for each UAV."""
