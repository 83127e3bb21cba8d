"""windback ground station: flies a multirotor offboard over MAVLink on round trips through wind."""
