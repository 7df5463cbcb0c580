# velkin in containers: the standard zenohd router, and each velkin process in a container of its
# own (one image, docker/Dockerfile), all talking through the router as Zenoh clients. The
# recorder writes to the ./runs volume; stopping the stack (docker compose down, or Ctrl-C) sends
# SIGINT, on which the recorder finishes its MCAP file.
#   docker compose -f docker/compose.yaml up --build
#   velkin call controller/end_effector_velocity vx=0 vy=0.2 vz=0 --mode client --connect tcp/127.0.0.1:7447
# Another arm: VELKIN_ROBOT=panda docker compose -f docker/compose.yaml up (a name velkin knows,
# or a URDF path inside the image).
name: velkin

x-velkin: &velkin
  image: velkin:latest
  build: { context: .., dockerfile: docker/Dockerfile }
  depends_on: [zenohd]
  restart: unless-stopped
  stop_grace_period: 10s

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["--config", "/etc/zenoh/zenohd.json5", "--listen", "tcp/0.0.0.0:7447"]
    volumes: ["./zenoh/zenohd.json5:/etc/zenoh/zenohd.json5:ro"]
    ports: ["127.0.0.1:7447:7447"]  # reachable from this host's loopback only

  sim:
    <<: *velkin
    command: ["sim", "--clock", "realtime", "--robot", "${VELKIN_ROBOT:-rrbot}", "--mode", "client", "--connect", "tcp/zenohd:7447"]

  kinematics:
    <<: *velkin
    command: ["kinematics", "--robot", "${VELKIN_ROBOT:-rrbot}", "--mode", "client", "--connect", "tcp/zenohd:7447"]

  controller:
    <<: *velkin
    command: ["controller", "--robot", "${VELKIN_ROBOT:-rrbot}", "--mode", "client", "--connect", "tcp/zenohd:7447"]

  recorder:
    <<: *velkin
    command: ["record", "--output", "/data/run.mcap", "--mode", "client", "--connect", "tcp/zenohd:7447"]
    volumes: ["./runs:/data"]
    restart: "no"
