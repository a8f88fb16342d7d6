# aamcm on one docker host, secured (docs/deploy.md):
#   a zenoh router (the official eclipse/zenoh image) with usrpwd and access control, and, as clients that log
#   in with their own identities, the sim server, two agent hosts and a recorder. One aamcm image, built once.
#
#   python -m protocol.access secrets docker/secrets     # random passwords (once); then make them readable by
#   sudo chown -R 10001 docker/secrets                  # uid 10001, the image's user (the router runs as root)
#   docker compose -f docker/compose.yaml build         # builds the aamcm image once (service sim)
#   docker compose -f docker/compose.yaml up            # recordings and results.json in the volume `recordings`
#   docker compose -f docker/compose.yaml --profile tools run --rm operator ctl --sim-id nyc \
#       --zenoh-config /etc/aamcm/zenoh/operator.json5 pause
#
# Order: the router starts; the recorder subscribes (healthy once it records); the sim starts after both and
# holds step 0 until both agent hosts have claimed their aircraft (--wait-hosts 2), so the whole window is
# flown under control and recorded from its reset event on. Multicast scouting is off in every config; the
# containers reach the router by its service name on one bridge network.
name: aamcm

x-aamcm: &aamcm
  image: aamcm:latest
  pull_policy: never  # the image of service sim, built once: `docker compose build`
  networks: [aamcm]
  init: true
  healthcheck: &health
    # each process touches its --health-file about once a second while it does its job
    test: ["CMD", "python", "-c",
           "import os, sys, time; sys.exit(time.time() - os.path.getmtime('/tmp/aamcm.health') > 15)"]
    interval: 5s
    timeout: 3s
    retries: 3
    start_period: 60s

services:
  router:
    image: eclipse/zenoh:${ZENOH_VERSION:-1.10.2}  # the same zenoh minor version as eclipse-zenoh in the image
    command: ["-c", "/etc/zenoh/router.json5"]
    configs:
      - source: zenoh_router
        target: /etc/zenoh/router.json5
    secrets: [zenoh_users]
    networks: [aamcm]
    ports: ["127.0.0.1:7447:7447"]  # this machine only; docs/deploy.md says how to open it to other hosts
    healthcheck:
      # listening on 7447 (0x1D27): read from /proc, no network tool needed in the image
      test: ["CMD-SHELL", "awk '$$4 == \"0A\" && $$2 ~ /:1D27$$/ {ok = 1} END {exit !ok}' /proc/net/tcp /proc/net/tcp6"]
      interval: 2s
      timeout: 2s
      retries: 15

  recorder:
    <<: *aamcm
    command: ["record", "--sim-id", "nyc", "--zenoh-config", "/etc/aamcm/zenoh/recorder.json5",
              "--out", "/recordings/session.mcap", "--until-end", "--timeout", "600",
              "--health-file", "/tmp/aamcm.health"]
    environment:
      AAMCM_ZENOH_PASSWORD_FILE: /run/secrets/recorder_password
    configs:
      - source: zenoh_recorder
        target: /etc/aamcm/zenoh/recorder.json5
    secrets: [recorder_password]
    volumes: ["recordings:/recordings"]
    depends_on:
      router: {condition: service_healthy}

  sim:
    <<: *aamcm
    build:
      context: ..
      dockerfile: docker/Dockerfile
    pull_policy: build
    command: ["sim", "--sim-id", "nyc", "--zenoh-config", "/etc/aamcm/zenoh/sim.json5", "--mode", "lockstep",
              "--task", "T3", "--seed", "0", "--day", "0", "--wait-hosts", "2", "--wait-hosts-timeout", "0",
              "--exit-at-end", "--results", "/recordings/results.json", "--flights", "/recordings/flights.json",
              "--health-file", "/tmp/aamcm.health"]
    environment:
      AAMCM_ZENOH_PASSWORD_FILE: /run/secrets/sim_password
    configs:
      - source: zenoh_sim
        target: /etc/aamcm/zenoh/sim.json5
    secrets: [sim_password]
    volumes: ["recordings:/recordings"]
    depends_on:
      router: {condition: service_healthy}
      recorder: {condition: service_healthy}

  h1:
    <<: *aamcm
    command: ["agent", "--sim-id", "nyc", "--zenoh-config", "/etc/aamcm/zenoh/h1.json5", "--host-id", "h1",
              "--kind", "heuristic", "--aircraft", "AC*[02468]", "--timeout", "600",
              "--health-file", "/tmp/aamcm.health"]
    environment:
      AAMCM_ZENOH_PASSWORD_FILE: /run/secrets/h1_password
    configs:
      - source: zenoh_h1
        target: /etc/aamcm/zenoh/h1.json5
    secrets: [h1_password]
    depends_on:
      router: {condition: service_healthy}

  h2:
    <<: *aamcm
    command: ["agent", "--sim-id", "nyc", "--zenoh-config", "/etc/aamcm/zenoh/h2.json5", "--host-id", "h2",
              "--kind", "heuristic", "--aircraft", "AC*[13579]", "--timeout", "600",
              "--health-file", "/tmp/aamcm.health"]
    environment:
      AAMCM_ZENOH_PASSWORD_FILE: /run/secrets/h2_password
    configs:
      - source: zenoh_h2
        target: /etc/aamcm/zenoh/h2.json5
    secrets: [h2_password]
    depends_on:
      router: {condition: service_healthy}

  operator:  # not started by `up`: `docker compose --profile tools run --rm operator ctl ...`
    <<: *aamcm
    profiles: [tools]
    command: ["ctl", "--sim-id", "nyc", "--zenoh-config", "/etc/aamcm/zenoh/operator.json5", "info"]
    environment:
      AAMCM_ZENOH_PASSWORD_FILE: /run/secrets/operator_password
    configs:
      - source: zenoh_operator
        target: /etc/aamcm/zenoh/operator.json5
    secrets: [operator_password]
    healthcheck: {disable: true}
    depends_on:
      router: {condition: service_healthy}

networks:
  aamcm: {}

volumes:
  recordings: {}

configs:
  zenoh_router: {file: ./zenoh/router.json5}
  zenoh_sim: {file: ./zenoh/sim.json5}
  zenoh_h1: {file: ./zenoh/h1.json5}
  zenoh_h2: {file: ./zenoh/h2.json5}
  zenoh_recorder: {file: ./zenoh/recorder.json5}
  zenoh_operator: {file: ./zenoh/operator.json5}

secrets:
  zenoh_users: {file: ./secrets/zenoh_users}
  sim_password: {file: ./secrets/sim_password}
  h1_password: {file: ./secrets/h1_password}
  h2_password: {file: ./secrets/h2_password}
  recorder_password: {file: ./secrets/recorder_password}
  operator_password: {file: ./secrets/operator_password}
