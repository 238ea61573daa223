"""A pure-Python MAVLink 2 multicopter emulator with ArduPilot Copter 4.7 and PX4 1.15
personalities (``habc-sitl``). It never imports habc_mission; what it shares with the link
(connection strings, the signing key, the mission item) comes from the neutral package mavwire.

Start one in-process with ``sitl.server.Emulator(sitl.server.SitlConfig(...))``; modules:
clock (simulated time), physics (pure state transition), trajectory (S-curve legs, corner
blending), modes (flight modes over a narrow view of the vehicle), personality and params (what
each autopilot looks like, as data the flight code reads), vehicle (state, arming, the tick),
handlers and commands (messages in), telemetry (messages out), failsafes (fence, GCS loss,
battery), battery, mission_store / mission_protocol / storage / fence (plans), transport (TCP
server, UDP outputs), signing, tlog, server (the process), bench, testing.
"""
