"""habc-mission: HABC waypoint planning, MAVLink missions, flight and clearance proof."""

__version__ = "0.1.0"
