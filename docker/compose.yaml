# A Zenoh router and the two sites, each in its own container, each site on its own
# network with the router (as two machines joined through a router host).
#
#   docker compose -f docker/compose.yaml -p telemap up --build
#
# Each site is a Zenoh client connecting to the router by its service name, scouting off,
# listening on nothing. Latency, jitter and loss are injected by telemap itself, on the
# sending side, per service through environment variables (defaults below), e.g.
#
#   TELEMAP_LATENCY_L2R=50ms TELEMAP_LOSS_R2L=2% docker compose -f docker/compose.yaml up
#
# For network-level faults on real hosts or containers with NET_ADMIN, see docker/netem.sh.
# Runs (recordings, summaries) go to the named volume `runs`: copy them out with
#   docker compose -f docker/compose.yaml cp local:/runs ./runs
# and open them with `telemap view runs/compose`. The README ("Across machines") says how
# to stream to a Rerun viewer on the host instead.
x-image: &image
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: telemap:latest
  stop_signal: SIGINT
  stop_grace_period: 10s
  volumes:
    - runs:/runs

services:
  router:
    <<: *image
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    networks: [local-net, remote-net]
    ports:
      - "127.0.0.1:7447:7447"

  local:
    <<: *image
    depends_on:
      router:
        condition: service_healthy
    networks: [local-net]
    command:
      - local
      - --mode=client
      - --connect=tcp/router:7447
      - --session=${TELEMAP_SESSION:-compose}
      - --scenario=${TELEMAP_SCENARIO:-pick-and-place}
      - --mapping=${TELEMAP_MAPPING:-locally-linear}
      - --latency=${TELEMAP_LATENCY_L2R:-20ms}
      - --jitter=${TELEMAP_JITTER_L2R:-0ms}
      - --loss=${TELEMAP_LOSS_L2R:-0%}
      - --duration=${TELEMAP_DURATION:-60s}
      - --run-dir=/runs/${TELEMAP_RUN:-compose}
      - --run-id=${TELEMAP_RUN:-compose}
      - --operator=virtual

  remote:
    <<: *image
    depends_on:
      router:
        condition: service_healthy
    networks: [remote-net]
    command:
      - remote
      - --mode=client
      - --connect=tcp/router:7447
      - --session=${TELEMAP_SESSION:-compose}
      - --scenario=${TELEMAP_SCENARIO:-pick-and-place}
      - --mapping=${TELEMAP_MAPPING:-locally-linear}
      - --latency=${TELEMAP_LATENCY_R2L:-20ms}
      - --jitter=${TELEMAP_JITTER_R2L:-0ms}
      - --loss=${TELEMAP_LOSS_R2L:-0%}
      - --duration=${TELEMAP_DURATION:-60s}
      - --run-dir=/runs/${TELEMAP_RUN:-compose}
      - --run-id=${TELEMAP_RUN:-compose}

networks:
  local-net: {}
  remote-net: {}

volumes:
  runs: {}
