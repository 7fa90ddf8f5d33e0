#!/bin/sh
# The `teleview netem` profiles as Linux `tc netem` on a real host's interface (root; needs the sch_netem
# kernel module, which the CI machines lack - hence Toxiproxy there). netem shapes egress only: run it on
# both hosts (onboard and ground) for latency on both directions, as Toxiproxy's profiles have.
#
#   deploy/netem/netem.sh IFACE wifi-good|wifi-bad|lte|satcom|clear
#   deploy/netem/netem.sh IFACE custom DELAY_MS JITTER_MS [RATE e.g. 1mbit]
#   deploy/netem/netem.sh IFACE outage SECONDS
set -eu
iface=${1:?usage: netem.sh IFACE PROFILE [args]}
what=${2:?usage: netem.sh IFACE PROFILE [args]}

apply() {  # delay_ms jitter_ms [rate]
    tc qdisc del dev "$iface" root 2>/dev/null || true
    if [ -n "${3:-}" ]; then
        tc qdisc add dev "$iface" root netem delay "$1ms" "$2ms" distribution normal rate "$3"
    else
        tc qdisc add dev "$iface" root netem delay "$1ms" "$2ms" distribution normal
    fi
    tc qdisc show dev "$iface"
}

case "$what" in
    wifi-good) apply 20 5 40mbit ;;    # 5 MB/s
    wifi-bad)  apply 80 40 8mbit ;;    # 1 MB/s
    lte)       apply 60 20 ;;
    satcom)    apply 600 0 ;;
    custom)    apply "${3:?delay ms}" "${4:?jitter ms}" "${5:-}" ;;
    outage)
        tc qdisc del dev "$iface" root 2>/dev/null || true
        tc qdisc add dev "$iface" root netem loss 100%
        sleep "${3:?seconds}"   # the outage itself
        tc qdisc del dev "$iface" root
        echo "netem: $iface down for $3 s, up again" ;;
    clear)     tc qdisc del dev "$iface" root 2>/dev/null || true; echo "netem: $iface clear" ;;
    *) echo "unknown profile $what: wifi-good wifi-bad lte satcom custom outage clear" >&2; exit 2 ;;
esac
