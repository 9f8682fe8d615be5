# A Zenoh router and the two sites, each in its own container.
#
#   docker compose -f docker/compose.yaml up --build
#
# Latency is injected by telemap itself (per direction, on the sending side), so no tc/netem
# is needed. Recordings and summaries land in ./runs on the host.
name: telemap

x-site: &site
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: telemap:latest
  depends_on: [router]
  volumes:
    - ../runs:/runs
  stop_signal: SIGINT
  stop_grace_period: 5s

services:
  router:
    <<: *site
    depends_on: []
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports:
      - "7447:7447"

  local:
    <<: *site
    command:
      - local
      - --connect=tcp/router:7447
      - --scenario=${TELEMAP_SCENARIO:-pick-and-place}
      - --mapping=${TELEMAP_MAPPING:-locally-linear}
      - --latency=${TELEMAP_LATENCY:-20ms}
      - --duration=${TELEMAP_DURATION:-60}
      - --run-dir=/runs/${TELEMAP_RUN:-compose}
      - --run-id=${TELEMAP_RUN:-compose}
      - --operator=virtual

  remote:
    <<: *site
    command:
      - remote
      - --connect=tcp/router:7447
      - --scenario=${TELEMAP_SCENARIO:-pick-and-place}
      - --mapping=${TELEMAP_MAPPING:-locally-linear}
      - --latency=${TELEMAP_LATENCY:-20ms}
      - --duration=${TELEMAP_DURATION:-60}
      - --run-dir=/runs/${TELEMAP_RUN:-compose}
      - --run-id=${TELEMAP_RUN:-compose}
