# PX4 SITL in SIH mode (simulation-in-hardware: PX4's own physics, no Gazebo), built from PX4's
# source (github.com/PX4/PX4-Autopilot), headless. PX4 sends its GCS MAVLink stream to
# 127.0.0.1:14550 (UDP) inside its network namespace, so the compose file runs the campaign in the
# same namespace (network_mode: service:px4-sih) and connects with udpin:0.0.0.0:14550.
# Home: PX4_HOME_LAT / PX4_HOME_LON / PX4_HOME_ALT, set by the compose file.
# (A public alternative: the px4io/px4-sitl image, SIH by default, on newer PX4 releases.)
#
#   docker build -f docker/px4-sih.Dockerfile -t px4-sih docker
FROM ubuntu:22.04
ARG PX4_TAG=v1.15.4
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update && apt-get install -y --no-install-recommends \
        ca-certificates git sudo lsb-release tzdata python3 python3-pip \
    && rm -rf /var/lib/apt/lists/*
RUN git clone --depth 1 --branch ${PX4_TAG} --recurse-submodules --shallow-submodules \
        https://github.com/PX4/PX4-Autopilot.git /px4
WORKDIR /px4
# PX4's own setup script; no NuttX cross-compiler and no simulator tools are needed for SIH.
RUN bash Tools/setup/ubuntu.sh --no-nuttx --no-sim-tools && rm -rf /var/lib/apt/lists/*
RUN make px4_sitl_default
RUN useradd --create-home --uid 1000 --shell /usr/sbin/nologin px4 \
    && mkdir -p /px4/build/px4_sitl_default/rootfs \
    && chown -R px4:px4 /px4/build
USER px4
# PX4 keeps its parameters and logs in the working directory, as `make px4_sitl` does.
WORKDIR /px4/build/px4_sitl_default/rootfs
ENV PX4_SYS_AUTOSTART=10040 \
    PX4_SIM_MODEL=sihsim_quadx \
    PX4_SIMULATOR=sihsim
EXPOSE 14550/udp
ENTRYPOINT ["/px4/build/px4_sitl_default/bin/px4"]
