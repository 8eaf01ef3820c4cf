# The bus-level simulation from one image: `docker compose up` (Compose v2) or `docker-compose up` (1.29).
#   router     a Zenoh router (the only listener; every other service is its client)
#   sim-world  the simulated world on the simulation clock (uwbf/@sim/clock)
#   follower   the follower, started automatically (arm, take off, follow), on the sim clock
#   viewer     Rerun: web viewer on http://localhost:9090 (gRPC 9876), and a .rrd in the `recordings` volume
# `docker compose --profile devices up sim-devices`: the device-level simulation (emulated Qorvo pty,
# MAVLink vehicle and QTM server with the real drivers, 1x wall clock) in one container.
# Settings: BASE_IMAGE (build), UWBF_SCENARIO, UWBF_SPEED, UWBF_VIEWER_SAVE (empty: no .rrd), WEB_PORT.
# Only Compose file format 3.x features (no `!reset`, no depends_on conditions): start order does not matter
# for Zenoh sessions (they retry until the router is up).
version: "3.9"

x-uwbf: &uwbf
  image: ${UWBF_IMAGE:-uwb-follow:latest}
  build:
    context: .
    dockerfile: deploy/Dockerfile
    args:
      BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
      EXTRAS: viewer,record,report,mocap
  init: true                  # tini as PID 1 forwards SIGTERM to uwbf and reaps children
  stop_signal: SIGTERM
  stop_grace_period: 5s       # every service closes its session within ~1 s of SIGTERM
  restart: "no"
  networks: [uwbf]
  environment:
    # a client that waits for the router instead of exiting when it starts first
    ZENOH_CONFIG: /etc/uwbf/zenoh/compose-client.json5

services:
  router:
    <<: *uwbf
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    environment:
      ZENOH_CONFIG: ""        # the embedded router config, not the clients' file
    healthcheck:
      test: ["CMD", "uwbf-healthcheck", "--connect", "tcp/127.0.0.1:7447", "router"]
      interval: 5s
      timeout: 4s
      retries: 5
      start_period: 5s

  sim-world:
    <<: *uwbf
    command: ["sim-world", "--connect", "tcp/router:7447", "--scenario", "${UWBF_SCENARIO:-paper-sim}",
              "--clock", "sim", "--speed", "${UWBF_SPEED:-1}", "--wait-follower-s", "120",
              "--duration-s", "${UWBF_DURATION_S:-3600}"]
    depends_on: [router]
    healthcheck:
      test: ["CMD", "uwbf-healthcheck", "--connect", "tcp/router:7447", "sim-world"]
      interval: 5s
      timeout: 4s
      retries: 5
      start_period: 10s

  follower:
    <<: *uwbf
    command: ["follower", "--connect", "tcp/router:7447", "--auto-start", "--clock", "sim"]
    depends_on: [router]
    healthcheck:
      test: ["CMD", "uwbf-healthcheck", "--connect", "tcp/router:7447", "follower"]
      interval: 5s
      timeout: 4s
      retries: 5
      start_period: 10s

  viewer:
    <<: *uwbf
    command: ["viewer", "--connect", "tcp/router:7447", "--clock", "sim", "--serve-web", "9090", "--grpc-port", "9876"]
    environment:
      ZENOH_CONFIG: /etc/uwbf/zenoh/compose-client.json5
      UWBF_SAVE: "${UWBF_VIEWER_SAVE-/recordings/viewer.rrd}"
    ports:
      - "${WEB_PORT:-9090}:9090"
      - "${GRPC_PORT:-9876}:9876"
    volumes:
      - recordings:/recordings
    depends_on: [router]
    healthcheck:
      test: ["CMD", "uwbf-healthcheck", "--connect", "tcp/router:7447", "viewer"]
      interval: 5s
      timeout: 4s
      retries: 5
      start_period: 15s

  # device-level simulation: real drivers against emulated devices (profile "devices")
  sim-devices:
    <<: *uwbf
    profiles: ["devices"]
    environment:
      ZENOH_CONFIG: ""        # the launcher runs its own router and clients inside this container
    command: ["sim", "--devices", "--scenario", "${UWBF_SCENARIO:-paper-sim}", "--duration", "${UWBF_DEVICES_DURATION_S:-95}",
              "--viewer", "record", "--no-figures", "--out", "/recordings/devices", "--quiet"]
    volumes:
      - recordings:/recordings

networks:
  uwbf: {}

volumes:
  recordings: {}
