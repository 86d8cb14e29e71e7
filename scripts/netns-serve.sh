#!/usr/bin/env bash
# Puts `ballrig serve` in a network namespace behind a veth pair with
# `tc netem delay` on the path from the camera side, as the rig's Ethernet
# would delay it, and leaves it running until Ctrl-C. Needs root and iproute2.
#
#   scripts/netns-serve.sh SESSION [DELAY]       (DELAY default 1ms)
#   ballrig replay SESSION --transport udp --serve-addr 10.77.0.2:9870 --latency 0
#
# The replay then sends real datagrams through the veth and netem; the
# service prints its counters and latencies (end to end includes netem) when
# stopped. Everything is removed on exit.
set -euo pipefail
session=${1:?usage: netns-serve.sh SESSION [DELAY]}
delay=${2:-1ms}
ns=ballrig-rig
bin=${BALLRIG:-$(dirname "$0")/../target/release/ballrig}
cleanup() { ip netns del "$ns" 2>/dev/null || true; ip link del brg-host 2>/dev/null || true; }
trap cleanup EXIT
cleanup
ip netns add "$ns"
ip link add brg-host type veth peer name brg-trk
ip link set brg-trk netns "$ns"
ip addr add 10.77.0.1/24 dev brg-host
ip link set brg-host up
ip netns exec "$ns" ip addr add 10.77.0.2/24 dev brg-trk
ip netns exec "$ns" ip link set brg-trk up
ip netns exec "$ns" ip link set lo up
# Camera hosts -> tracker: the host side's egress. Kernels without sch_netem
# refuse this: then replay with --latency DELAY instead of 0.
if ! tc qdisc add dev brg-host root netem delay "$delay"; then
  echo "netem unavailable: replay with --latency $delay (the sender injects it)" >&2
fi
ip netns exec "$ns" "$bin" serve --calibration "$session" --listen 10.77.0.2:9870 --session-time
