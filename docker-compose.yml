# The bus-level simulation from one image: `docker compose up --exit-code-from run` (Compose v2) or
# `docker-compose up --exit-code-from run` (1.29): the same follow as `uwbf sim --scenario $UWBF_SCENARIO`
# (the scenario's follower settings and duration, from `uwbf sim --print-args`), ending when the scenario ends.
#   router     a Zenoh router (the only listener; every other service is its client)
#   run        `uwbf sim --attach`: records the follow and writes the run folder (metrics.json, report.md,
#              figures) into the `recordings` volume at the scenario's end; its exit ends the compose run
#   sim-world  the simulated world on the simulation clock (uwbf/@sim/clock); starts once `run` records
#   follower   the follower, started automatically (arm, take off, follow), on the sim clock
#   viewer     Rerun: the live view at http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9876%2Fproxy
#              (printed in its log), and a .rrd in the `recordings` volume
# `docker compose --profile devices up sim-devices`: the device-level simulation (emulated Qorvo pty,
# MAVLink vehicle and QTM server with the real drivers, 1x wall clock) in one container.
# Settings: BASE_IMAGE (build), UWBF_SCENARIO (paper-sim), UWBF_SPEED (1), UWBF_VIEWER_SAVE (empty: no .rrd),
# WEB_PORT (9090), GRPC_PORT (9876; the link's ?url= names it, so publish it on the same port),
# UWBF_VEHICLES (1; the simulated vehicles uav1..uavN), UWBF_VEHICLE (uav1; the vehicle a follower container drives).
#
# Several vehicles, as `uwbf sim --vehicles N` (each its own target 6 m east of the previous one, one world, one
# clock; the world starts once every follower is up; `run` writes run/uavK/ and run/fleet.json): one follower
# container per vehicle, started with its vehicle's name (the world waits for all of them):
#   export UWBF_VEHICLES=3
#   docker compose up -d router viewer follower                                  # follower of uav1
#   for k in 2 3; do docker compose run -d --no-deps -e UWBF_VEHICLE=uav$k follower; done
#   docker compose up --no-deps --exit-code-from run run sim-world               # exit 1: a vehicle did not follow
#   docker compose down --remove-orphans                                         # the extra followers too
# (`--scale follower=N` cannot work: every replica would claim the same vehicle and all but one refuse to start.)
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

  run:
    <<: *uwbf
    command: ["sim", "--attach", "tcp/router:7447", "--scenario", "${UWBF_SCENARIO:-paper-sim}", "--speed", "${UWBF_SPEED:-1}",
              "--vehicles", "${UWBF_VEHICLES:-1}", "--out", "/recordings/run"]
    volumes:
      - recordings:/recordings
    depends_on: [router]
    healthcheck:
      test: ["CMD", "uwbf-healthcheck", "--connect", "tcp/router:7447", "launcher"]
      interval: 5s
      timeout: 4s
      retries: 5
      start_period: 15s

  sim-world:
    <<: *uwbf
    # the scenario's own duration and settings, exactly as `uwbf sim` gives them; waits until `run` records
    entrypoint: ["sh", "-c"]
    command:
      - >-
        until uwbf-healthcheck --connect tcp/router:7447 launcher >/dev/null 2>&1; do sleep 1; done;
        args=$$(uwbf sim --scenario "$$UWBF_SCENARIO" --speed "$$UWBF_SPEED" --vehicles "$$UWBF_VEHICLES" --print-args sim-world) &&
        eval "set -- $$args" && exec uwbf sim-world --connect tcp/router:7447 --clock sim "$$@"
    environment:
      ZENOH_CONFIG: /etc/uwbf/zenoh/compose-client.json5
      UWBF_SCENARIO: "${UWBF_SCENARIO:-paper-sim}"
      UWBF_SPEED: "${UWBF_SPEED:-1}"
      UWBF_VEHICLES: "${UWBF_VEHICLES:-1}"
    depends_on: [router]
    healthcheck:
      test: ["CMD", "uwbf-healthcheck", "--connect", "tcp/router:7447", "sim-world"]
      interval: 5s
      timeout: 4s
      retries: 5
      start_period: 30s

  follower:
    <<: *uwbf
    # the scenario's preset, controller and [follower] settings (geofence, tracker, ...), as `uwbf sim` gives them
    # (with several vehicles also the drone-to-drone guard); the vehicle from UWBF_VEHICLE (CommonSettings reads it)
    entrypoint: ["sh", "-c"]
    command:
      - >-
        args=$$(uwbf sim --scenario "$$UWBF_SCENARIO" --vehicles "$$UWBF_VEHICLES" --print-args follower) && eval "set -- $$args" &&
        exec uwbf follower --connect tcp/router:7447 "$$@"
    environment:
      ZENOH_CONFIG: /etc/uwbf/zenoh/compose-client.json5
      UWBF_SCENARIO: "${UWBF_SCENARIO:-paper-sim}"
      UWBF_VEHICLES: "${UWBF_VEHICLES:-1}"
      UWBF_VEHICLE: "${UWBF_VEHICLE:-uav1}"
    depends_on: [router]
    healthcheck:
      test: ["CMD", "uwbf-healthcheck", "--connect", "tcp/router:7447", "follower"]
      interval: 5s
      timeout: 4s
      retries: 5
      start_period: 15s

  viewer:
    <<: *uwbf
    command: ["viewer", "--connect", "tcp/router:7447", "--clock", "sim", "--serve-web", "9090", "--grpc-port", "9876",
              "--link-host", "localhost"]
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
    command: ["sim", "--devices", "--scenario", "${UWBF_SCENARIO:-paper-sim}", "--duration-s", "${UWBF_DEVICES_DURATION_S:-95}",
              "--viewer", "record", "--no-figures", "--out", "/recordings/devices", "--quiet"]
    volumes:
      - recordings:/recordings

networks:
  uwbf: {}

volumes:
  recordings: {}
