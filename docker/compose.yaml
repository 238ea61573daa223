# Campaigns of the paper's 11 cases against real autopilots in SITL:
#   ArduPilot Copter SITL (built from source)  <-- tcp:ardupilot-sitl:5760 --  campaign-ardupilot
#   PX4 SITL in SIH mode (built from source)   <-- udpin:0.0.0.0:14550    --  campaign-px4
#
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit --exit-code-from campaign-ardupilot campaign-ardupilot
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit --exit-code-from campaign-px4 campaign-px4
#   docker compose -f docker/compose.yaml cp campaign-ardupilot:/results ./results
#
# Both SITLs start at the paper scenario's origin (ArduPilot's default home, CMAC). A real SITL
# cannot be moved between cases, so the campaign re-anchors each case's map at the vehicle's position
# (--anchor-at-vehicle) before it uploads and flies it.
name: habc-mission

services:
  ardupilot-sitl:
    build:
      context: .
      dockerfile: ardupilot-sitl.Dockerfile
      args:
        COPTER_TAG: Copter-4.6.2
    image: habc-mission/ardupilot-copter-sitl
    command: ["--home=-35.363261,149.165230,584,0", "--speedup", "${SITL_SPEEDUP:-1}"]

  px4-sih:
    build:
      context: .
      dockerfile: px4-sih.Dockerfile
      args:
        PX4_TAG: v1.15.4
    image: habc-mission/px4-sih
    environment:
      PX4_HOME_LAT: "-35.363261"
      PX4_HOME_LON: "149.165230"
      PX4_HOME_ALT: "584.0"
      PX4_SIM_SPEED_FACTOR: "${SITL_SPEEDUP:-1}"

  campaign-ardupilot:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: habc-mission
    depends_on:
      - ardupilot-sitl
    command: ["campaign", "--scenario", "paper", "--connect", "tcp:ardupilot-sitl:5760",
              "--anchor-at-vehicle", "--connect-timeout", "120", "--out", "/results/ardupilot"]
    volumes:
      - results:/results

  campaign-px4:
    image: habc-mission
    build:
      context: ..
      dockerfile: docker/Dockerfile
    depends_on:
      - px4-sih
    # PX4 SITL sends its GCS stream to 127.0.0.1:14550 of its own network namespace: share it.
    network_mode: "service:px4-sih"
    command: ["campaign", "--scenario", "paper", "--connect", "udpin:0.0.0.0:14550",
              "--anchor-at-vehicle", "--connect-timeout", "120", "--out", "/results/px4"]
    volumes:
      - results:/results

volumes:
  results:
