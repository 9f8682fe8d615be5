# telemap: one image for the router and both sites (the command picks the role).
#
#   docker build -f docker/Dockerfile -t telemap:latest .      (from the repository root)
#
# The install steps are docker/install.sh, which tests/test_docker.py also runs in a fresh
# venv (no Docker engine there); the package folders copied below are checked against
# pyproject.toml by the same test.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    MUJOCO_GL=egl \
    PIP_NO_CACHE_DIR=1

# libgl/libegl: MuJoCo's wheel links them even when nothing is rendered. gcc builds the
# C kernel of the impedance law (robot/_native.c), and is removed again after the install.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libgl1 libegl1 libglib2.0-0 gcc libc6-dev \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/telemap
COPY pyproject.toml README.md ./
COPY base base
COPY mapping mapping
COPY protocol protocol
COPY robot robot
COPY core core
COPY local_site local_site
COPY remote_site remote_site
COPY cli cli
COPY docker/install.sh docker/healthcheck.py docker/
RUN sh docker/install.sh /opt/telemap \
 && apt-get purge -y --auto-remove gcc libc6-dev

# Not root: the sites need no privilege (tc netem needs NET_ADMIN, see docker/netem.sh,
# and runs as root in its own `docker exec`). Runs are written to the /runs volume.
RUN useradd --create-home --uid 1000 telemap \
 && mkdir -p /runs && chown telemap:telemap /runs
USER telemap
WORKDIR /runs
VOLUME ["/runs"]

# Healthy = the router listens on its port / a site holds its connection to the router.
HEALTHCHECK --interval=5s --timeout=3s --start-period=30s --retries=3 \
  CMD ["python", "/opt/telemap/docker/healthcheck.py"]

ENTRYPOINT ["telemap"]
CMD ["--help"]
