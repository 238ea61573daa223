"""Plan -> mission: the item builder (items.py), the corner-cut model and its holds (corner_cut.py;
PX4's corner model in px4_track.py) and the geofence (fence.py). Geodesy and scaling live in
habc_mission.frames."""
