"""How closely an autopilot's own position follows a mission, where that limits the verify margin.

PX4 flies, and reports, an EKF2 estimate fused from GPS. On PX4 1.15.4 SIH the simulated receiver
adds 0.2 m white noise (sensor_gps_sim/SensorGpsSim.cpp, no parameter changes it); with EKF2 told
SIH's real sensor noise (sitl/real.py PX4_SIH_EKF2) the estimate stays within ~0.1 m of SIH's
groundtruth, but the vehicle itself drifts 0.3-0.7 m sideways in the takeoff climb and hunts for the
0.2 m acceptance radius at each waypoint, so its track strays 0.3-0.7 m from the path on the paper
map. Measured flights of case 1 (docs/px4-sih.md): at the paper's size (verify margin 0.1 m) it
passes only by chance; from ``--scale 5`` (verify margin 0.5 m) every flight passed.

:func:`margin_note` says so before a flight whose verify margin is under that: a note, not a
refusal (a PX4 on RTK GPS flies far closer; the rule is what PX4 on plain GPS was measured to need).
ArduPilot SITL's simulated GPS has no noise by default and stayed within 0.13 m: no rule.
"""
from __future__ import annotations

PX4_MIN_VERIFY_MARGIN_M = 0.5  # the smallest verify margin every measured PX4 SIH flight kept


def margin_note(autopilot: str, verify_margin_m: float, scale: float = 1.0) -> str | None:
    """One line for a flight on ``autopilot`` with this verify margin at ``--scale scale``, or None
    when the margin is enough for what the autopilot's position does."""
    if autopilot != "px4" or verify_margin_m >= PX4_MIN_VERIFY_MARGIN_M:
        return None
    needed_scale = scale * PX4_MIN_VERIFY_MARGIN_M / max(verify_margin_m, 1e-9)
    return (f"note: PX4 on GPS needs a verify margin of at least {PX4_MIN_VERIFY_MARGIN_M:g} m (its track "
            f"strayed 0.3-0.7 m from the path on PX4 1.15 SIH, docs/px4-sih.md); this flight's is "
            f"{verify_margin_m:.2f} m, so expect exit 4: fly --scale {needed_scale:.3g} or more, "
            "or plan with a larger --margin")
