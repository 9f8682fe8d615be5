#!/bin/sh
# The image's install steps, runnable outside Docker too (tests/test_docker.py runs them in
# a fresh venv): install telemap from the checkout at $1 with the C law built, then prove it.
#
#   docker/install.sh /opt/telemap            # in the image (system pip)
#   PIP=/tmp/venv/bin/pip PYTHON=/tmp/venv/bin/python docker/install.sh .
set -eu
SRC=${1:-.}
PIP=${PIP:-pip}
PYTHON=${PYTHON:-python}
"$PIP" install --no-cache-dir "$SRC[secure]"
# The C kernel of the impedance law must be there (the pure-Python fallback is ~20x slower).
"$PYTHON" -c "import telemap.robot.native as n; assert n.BACKEND == 'c', n.REASON; print('telemap: C law built')"
"$PYTHON" -m telemap --help >/dev/null
