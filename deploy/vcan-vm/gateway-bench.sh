#!/bin/sh
# Runs INSIDE the vcan VM (busybox sh): our gateway (`bench gateway`) against the kernel's
# can-gw, in one VM run (TCG makes absolute numbers meaningless; ratios count).
#
#   tests/bench/gateway-latency        (host wrapper: builds bench, boots the VM with this)
#
# (a) latency vcan0 -> vcan1 of `cangw -A -s vcan0 -d vcan1 -e`, (b) of
#     `bench gateway --b1 vcan0 --b2 vcan1` with an empty script (pass-through), blocking
#     in ppoll (the default), and (s) of the same spinning (SPIN_ARGS, default
#     `--poll-us 0 --rt-priority 50 --cpu 1`, with cangen kept on CPU 0), all from the
#     kernel receive stamps candump prints for the same frame on both interfaces, same
#     cangen frame pattern; ROUNDS rounds of a, b, s, pooled.
# (c) loss at full 1 Mbit/s load: LOAD_RATE frames/s of 8-byte standard frames for
#     LOAD_S seconds, played by canplayer into vcan0, our gateway forwarding to vcan1;
#     frames counted on vcan1 by candump -d (sequence numbers in the payload) and by
#     the gateway's own counters.
#
# Environment: FRAMES per latency round (default 500), GAP_MS between them (2),
# ROUNDS (4; interleaved, so both see the same host-load windows), LOAD_S (60; 0
# skips c), LOAD_RATE (9009), BENCH (/bin/bench), GATEWAY_ARGS (extra options for our
# gateway, e.g. "--rt-priority 50"), SPIN_ARGS (the spinning gateway's options), GEN_CPU
# (pin cangen to this CPU, for a and b).
# Prints `RESULT key=value` lines on stdout; exits non-zero when a part could not run.
set -eu
frames="${FRAMES:-500}"
gap="${GAP_MS:-2}"
rounds="${ROUNDS:-4}"
load_s="${LOAD_S:-60}"
rate="${LOAD_RATE:-9009}"
bench="${BENCH:-/bin/bench}"
extra="${GATEWAY_ARGS:-}"
spin_args="${SPIN_ARGS:---poll-us 0 --rt-priority 50 --cpu 1}"
pin=""
[ -n "${GEN_CPU:-}" ] && pin="taskset $((1 << GEN_CPU))"
work=/tmp/gwbench
mkdir -p "$work"
echo 'version = 1' >"$work/empty.toml"

# Room in every socket's receive queue (candump's and ours) for bursts while the guest
# is descheduled by the host.
echo 33554432 >/proc/sys/net/core/rmem_max
echo 16777216 >/proc/sys/net/core/rmem_default

# Starts our gateway in the background (pid in $gw) with options $2 (default the
# GATEWAY_ARGS) and waits for its start line.
start_gateway() {
  # shellcheck disable=SC2086
  "$bench" gateway --b1 vcan0 --b2 vcan1 --script "$work/empty.toml" \
    --summary "$work/$1.summary.json" ${2:-$extra} >"$work/$1.stdout" 2>"$work/$1.stderr" &
  gw=$!
  n=0
  until grep -q 'gateway: B1' "$work/$1.stderr" 2>/dev/null; do
    n=$((n + 1))
    if [ "$n" -gt 200 ]; then
      echo "bench gateway did not start:" >&2
      cat "$work/$1.stderr" >&2
      exit 1
    fi
    sleep 0.05
  done
}

stop_gateway() {
  kill -INT "$gw"
  wait "$gw" || { echo "bench gateway failed:" >&2; cat "$work/$1.stderr" >&2; exit 1; }
}

# One latency round: cangen into vcan0 with candump on both; latencies (us) to $1.us.
measure() {
  candump -L vcan0 vcan1 >"$work/$1.log" &
  dump=$!
  sleep 1
  $pin cangen vcan0 -g "$gap" -n "$frames" -I i -L 8 -D i
  sleep 1
  kill "$dump"
  wait "$dump" 2>/dev/null || true
  awk '
    { gsub(/[()]/, "", $1); split($1, t, "."); us = t[1] * 1000000 + t[2] }
    $2 == "vcan0" { sent[$3] = us }
    $2 == "vcan1" && ($3 in sent) { print us - sent[$3]; delete sent[$3] }
  ' "$work/$1.log" >"$work/$1.us"
  got=$(wc -l <"$work/$1.us")
  if [ "$got" -lt $((frames * 95 / 100)) ]; then
    echo "$1: only $got of $frames frames were forwarded" >&2
    exit 1
  fi
}

# p50/p99/max of the latencies in the files given, as "p50=.. p99=.. max=.. n=..".
stats() {
  cat "$@" | sort -n >"$work/pooled.us"
  n=$(wc -l <"$work/pooled.us")
  pick() { sed -n "$(( ($1 * n + 999) / 1000 ))p" "$work/pooled.us"; }
  echo "n=$n p50=$(pick 500) p90=$(pick 900) p99=$(pick 990) max=$(tail -n1 "$work/pooled.us")"
}

cangw -F
r=1
while [ "$r" -le "$rounds" ]; do
  cangw -A -s vcan0 -d vcan1 -e
  measure "cangw-$r"
  cangw -F
  start_gateway "ours-$r"
  measure "ours-$r"
  stop_gateway "ours-$r"
  start_gateway "spin-$r" "$spin_args"
  gen_pin="$pin"
  pin="taskset 1"
  measure "spin-$r"
  pin="$gen_pin"
  stop_gateway "spin-$r"
  r=$((r + 1))
done
cangw_stats=$(stats "$work"/cangw-*.us)
ours_stats=$(stats "$work"/ours-*.us)
spin_stats=$(stats "$work"/spin-*.us)
echo "RESULT latency_cangw_us $cangw_stats"
echo "RESULT latency_ours_us $ours_stats"
echo "RESULT latency_spin_us $spin_stats ($spin_args)"
# How the tails are spread over time: runs of consecutive slow frames are the guest
# being descheduled by the host, a lone slow frame a missed wake-up.
for who in cangw ours spin; do
  cat "$work/$who"-*.us | awk -v who="$who" '
    $1 > 1000 { slow++; if (prev) run++ ; prev = 1; next } { prev = 0 }
    END { printf "RESULT latency_tail_%s over_1ms=%d of_which_right_after_another=%d\n", who, slow, run }'
done
get() { echo "$2" | tr ' ' '\n' | sed -n "s/^$1=//p"; }
awk -v c50="$(get p50 "$cangw_stats")" -v c99="$(get p99 "$cangw_stats")" \
    -v o50="$(get p50 "$ours_stats")" -v o99="$(get p99 "$ours_stats")" \
    -v s50="$(get p50 "$spin_stats")" -v s99="$(get p99 "$spin_stats")" 'BEGIN {
  printf "RESULT latency_ratio p50=%.2f p99=%.2f\n", o50 / c50, o99 / c99
  printf "RESULT latency_ratio_spin p50=%.2f p99=%.2f\n", s50 / c50, s99 / c99
}'
# Our gateway's own view of the last round (receive stamp to send, log2 buckets).
sed -n 's/^forwarding latency/RESULT ours_self_reported forwarding latency/p; s/^clock: /RESULT guest_clock /p' \
  "$work/ours-$rounds.stdout"

[ "$load_s" -gt 0 ] || exit 0

# (c) A frame every 1e6/rate us; id 0x123, payload the 64-bit sequence number (big endian).
total=$((load_s * rate))
awk -v n="$total" -v rate="$rate" 'BEGIN {
  for (k = 0; k < n; k++) {
    t = k / rate
    s = int(t); u = int((t - s) * 1000000 + 0.5); if (u >= 1000000) { s++; u -= 1000000 }
    printf "(%d.%06d) vcan0 123#%08X%08X\n", s + 1, u, int(k / 4294967296), k % 4294967296
  }
}' >"$work/load.play"
start_gateway load
# Only vcan1 is logged: canplayer's schedule is known, and the gateway counts what reached
# its B1 socket; one candump on one interface keeps the guest's own load down. -d makes
# candump report the frames its socket dropped, so its misses are not blamed on us.
candump -L -d vcan1 >"$work/load.log" &
dump=$!
sleep 1
t0=$(date +%s)
canplayer -I "$work/load.play"
t1=$(date +%s)
# candump may be behind (a SCHED_FIFO gateway starves it): wait until its log stops
# growing, so frames still queued for it are not counted as lost.
before=-1
now=$(wc -l <"$work/load.log")
waited=0
while [ "$now" != "$before" ] && [ "$waited" -lt 120 ]; do
  before=$now
  sleep 1
  now=$(wc -l <"$work/load.log")
  waited=$((waited + 1))
done
kill "$dump"
wait "$dump" 2>/dev/null || true
stop_gateway load
# Each payload once? (the sequence number is the whole payload)
awk -v total="$total" -v rate="$rate" -v wall=$((t1 - t0)) '
  /^\(/ { got++; if ($3 in seen) dup++; seen[$3] = 1; next }
  /DROPCOUNT/ { for (i = 1; i <= NF; i++) if ($i == "drops") d = $(i + 1); gsub(/[^0-9]/, "", d); dumpdrops = d }
  END {
    printf "RESULT load planned=%d at %d/s over %d s (canplayer took %d s wall); candump on vcan1: received=%d duplicates=%d candump_own_drops=%d; lost=%d\n", total, rate, total / rate, wall, got, dup + 0, dumpdrops + 0, total - got - dumpdrops
  }' "$work/load.log"
sed -n 's/^gateway: /RESULT load_gateway /p; s/^B1->B2/RESULT load_table B1->B2/p' "$work/load.stdout"
