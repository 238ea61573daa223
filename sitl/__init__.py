"""A pure-Python MAVLink 2 multicopter emulator with ArduPilot Copter 4.7 and PX4 1.15
personalities (``habc-sitl``). It never imports habc_mission.

Start one in-process with ``sitl.server.Emulator(sitl.server.SitlConfig(...))``; modules:
clock (simulated time), physics (pure state transition), trajectory (S-curve legs, corner
blending), modes (flight modes), personality and params (what each autopilot looks like),
vehicle (state + protocols), telemetry, commands, mission_store / mission_protocol / fence
(plans), transport (TCP server, UDP outputs), tlog, server (the process), bench, testing.
"""
