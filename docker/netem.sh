#!/bin/sh
# Network-level delay, jitter and loss on one interface with tc netem (Linux, root or
# CAP_NET_ADMIN: a real host, or a container started with --cap-add NET_ADMIN).
#
#   docker/netem.sh eth0 50ms 5ms 1%     # 50 ms delay, ±5 ms jitter (normal), 1 % loss
#   docker/netem.sh eth0 show            # what is applied now
#   docker/netem.sh eth0 off             # remove it
#
# In the compose setup, as root inside a site's container (the image runs as `telemap`):
#   docker compose -f docker/compose.yaml exec -u root local sh /opt/telemap/docker/netem.sh eth0 50ms
# which needs `cap_add: [NET_ADMIN]` on that service and iproute2 in the image
# (apt-get install iproute2; the image does not ship it).
#
# It applies to everything the interface sends (egress), so on a site's interface it delays
# that site's direction only, like telemap's own --latency (which works everywhere, needs no
# privilege and is what the compose file uses). Not run on the machines telemap is developed
# on (no netem module there): the tests use a userspace delay proxy in network namespaces.
set -eu
usage() { echo "usage: $0 IFACE DELAY [JITTER [LOSS]] | IFACE show | IFACE off" >&2; exit 2; }
[ $# -ge 2 ] || usage
dev=$1
need_tc() {
  command -v tc >/dev/null 2>&1 || { echo "netem.sh: tc not found (apt-get install iproute2)" >&2; exit 2; }
}
case $2 in
  show) need_tc; exec tc qdisc show dev "$dev" ;;
  off) need_tc; tc qdisc del dev "$dev" root 2>/dev/null || true; echo "netem.sh: $dev: no netem"; exit 0 ;;
esac
delay=$2; jitter=${3:-0ms}; loss=${4:-0%}
for v in "$delay" "$jitter"; do
  case $v in *[0-9]ms|*[0-9]us|*[0-9]s) ;; *) echo "netem.sh: $v: give a time like 20ms" >&2; exit 2 ;; esac
done
case $loss in *[0-9]%) ;; *) echo "netem.sh: $loss: give a loss like 1%" >&2; exit 2 ;; esac
need_tc
set -- delay "$delay"
[ "$jitter" = 0ms ] || set -- "$@" "$jitter" distribution normal
[ "$loss" = 0% ] || set -- "$@" loss random "$loss"
tc qdisc replace dev "$dev" root netem "$@"
echo "netem.sh: $dev: netem $*"
