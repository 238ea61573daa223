# habc-mission in a container: the planner, the MAVLink link, the campaign runner and the bundled
# emulator (habc-sitl), installed from this repository as a normal (non-editable) package.
#
#   docker build -f docker/Dockerfile -t habc-mission .          (from the repository root)
#   docker run --rm habc-mission fly --scenario case1            (flies on the bundled emulator)
#
# The compose file next to this one runs campaigns against ArduPilot and PX4 SITL with it.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg

# An unprivileged user owns the results directory; nothing runs as root after the install.
RUN useradd --create-home --uid 1000 --shell /usr/sbin/nologin habc \
    && mkdir -p /results \
    && chown habc:habc /results

WORKDIR /opt/habc-mission
COPY pyproject.toml README.md ./
COPY habc_mission/ habc_mission/
COPY sitl/ sitl/
COPY scenarios/ scenarios/
# The mavproxy extra adds the ground station, so `mavproxy.py ... module load habc_mission.mavproxy_habc`
# works inside the container too.
RUN pip install ".[mavproxy]" \
    && habc-mission --help > /dev/null

USER habc
WORKDIR /home/habc
ENTRYPOINT ["habc-mission"]
CMD ["campaign", "--scenario", "paper", "--out", "/results/emulator"]
