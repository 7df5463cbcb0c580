# One image for every velkin process: the container's command is the velkin subcommand.
#   docker build -f docker/Dockerfile -t velkin .
#   docker run --rm velkin kinematics --mode client --connect tcp/zenohd:7447
FROM python:3.11-slim

# pybullet builds from source where no wheel fits: keep a compiler at hand for that case.
RUN apt-get update \
    && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /src
COPY pyproject.toml README.md ./
COPY services services
COPY schemas schemas
COPY sim sim
RUN pip install --no-cache-dir '.[foxglove,ros2]' && rm -rf /src

RUN useradd --create-home --uid 1000 velkin && mkdir -p /data && chown velkin /data
USER velkin
WORKDIR /data
ENV CI=true VELKIN_LOG_LEVEL=INFO

# SIGINT is what every velkin process stops cleanly on: the recorder finishes its MCAP file.
STOPSIGNAL SIGINT
ENTRYPOINT ["velkin"]
CMD ["--help"]
