"""windback's physics as the simulator of a real PX4 or ArduPilot firmware (``sitl --firmware``).

physics.py is the pure-math vehicle (wind, rigid body, rotors, sensors) driven by a firmware's
motor outputs; px4.py and ardupilot.py are the two firmwares' simulator interfaces; truth.py
sends what only the simulation knows to the ground station; run.py is the command line.
"""


class FirmwareLinkError(Exception):
    """The firmware's simulator connection failed or stopped answering."""
