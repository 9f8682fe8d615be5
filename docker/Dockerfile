# telemap: one image for the router and both sites (the command picks the role).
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
RUN pip install . \
 && python -c "import telemap.robot.native as n; assert n.BACKEND == 'c', n.REASON" \
 && apt-get purge -y --auto-remove gcc libc6-dev

WORKDIR /runs
ENTRYPOINT ["telemap"]
CMD ["--help"]
