"""Real airspace: no-fly zones from geodetic files, planning between geodetic points, and rerouting
an existing mission around them (issue 13).

    zones          Zone (lat/lon shapes, altitude band, own margin), the checks every reader shares
    geojson_zones  GeoJSON (RFC 7946) Polygon / MultiPolygon / Point + radius_m
    kml_zones      KML / KMZ polygons (through missionfiles.kml)
    plan_zones     a QGroundControl .plan's geofence (through missionfiles.qgc_plan)
    osm_zones      OpenStreetMap buildings from a .osm.pbf (pyrosm, optional)
    sources        read_zones(path): the reader by file name
    local          the zones converted once to the local ENU frame; a Scenario per altitude band
    route          plan between (lat, lon) points
    reroute        an existing mission's legs that cross a zone replaced by planned paths
    plan_document  the rerouted mission written back into its .plan, other items untouched
    vehicle        the mission on a vehicle rerouted in place (download, reroute, upload)
    citybench      the city experiment of the issue (tools/bench_city.py)

Data flow: zone files -> [Zone] -> LocalZones -> Scenario -> plan() -> Plan / mission items.
"""
