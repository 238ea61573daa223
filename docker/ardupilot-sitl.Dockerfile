# ArduPilot Copter SITL built from ArduPilot's source (github.com/ArduPilot/ardupilot), headless.
# serial0 listens on TCP 5760 on every interface, so other compose services connect with
# tcp:ardupilot-sitl:5760. The home (--home) is passed by the compose file.
#
#   docker build -f docker/ardupilot-sitl.Dockerfile -t ardupilot-copter-sitl docker
ARG UBUNTU=ubuntu:22.04
FROM ${UBUNTU} AS build
ARG COPTER_TAG=Copter-4.6.2
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update && apt-get install -y --no-install-recommends \
        ca-certificates git g++ make python3 python3-pip python3-dev pkg-config \
    && rm -rf /var/lib/apt/lists/*
# The waf build needs these Python packages (ArduPilot's Tools/environment_install lists them;
# dronecan generates the DroneCAN messages, empy 3 the MAVLink headers).
RUN pip3 install --no-cache-dir empy==3.3.4 future lxml pexpect pymavlink dronecan
RUN git clone --depth 1 --branch ${COPTER_TAG} --recurse-submodules --shallow-submodules \
        https://github.com/ArduPilot/ardupilot.git /ardupilot
WORKDIR /ardupilot
RUN ./waf configure --board sitl && ./waf copter

FROM ${UBUNTU}
RUN useradd --create-home --uid 1000 --shell /usr/sbin/nologin ardupilot
COPY --from=build /ardupilot/build/sitl/bin/arducopter /usr/local/bin/arducopter
COPY --from=build /ardupilot/Tools/autotest/default_params/copter.parm /etc/ardupilot/copter.parm
USER ardupilot
WORKDIR /home/ardupilot
EXPOSE 5760
ENTRYPOINT ["/usr/local/bin/arducopter", "--model", "+", "--defaults", "/etc/ardupilot/copter.parm", "-I0"]
# Canberra (CMAC), ArduPilot's default SITL home and the paper scenario's origin.
CMD ["--home=-35.363261,149.165230,584,0", "--speedup", "1"]
