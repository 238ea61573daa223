"""Readers (and writers) of the mission files ground stations write, one module per format.

    qgc_plan      QGroundControl .plan: SimpleItems, survey / corridor / structure scans, fence, rally
    structure_scan  the items of a StructureScan (a .plan stores its parameters only)
    mp_fence      Mission Planner / MAVProxy .fen, .poly (fence polygons) and .rally files
    kml           KML / KMZ polygons as fence polygons
    zones         fence and rally items from shapes, and shapes back from items
    qtjson        JSON text in Qt's layout (byte-stable .plan round trips)
    common        frames, degE7 positions and file text, shared by every reader

habc_mission.formats.read_mission_file chooses the reader; QGC WPL 110 is still in formats.py.
"""
