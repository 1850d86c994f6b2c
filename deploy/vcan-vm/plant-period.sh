#!/bin/sh
# Runs INSIDE the vcan VM (busybox sh): can the plant loop keep a given period in the
# guest? For each period in PERIODS it runs, one after the other, on the same guest:
#   1. `bench rig plant --can vcan0` alone (open-loop step steer, skip policy, candump
#      -L vcan0 listening, as in tests/vcan_plant.rs);
#   2. the peer: cyclictest at the same interval and the same (default, SCHED_OTHER)
#      scheduling, measuring the same thing (clock_nanosleep TIMER_ABSTIME to a grid,
#      then now - deadline), so its latency is what the guest gives any sleeper;
#   3. the closed loop of tests/vcan_ecu.rs: `bench ecu vdc --can vcan0` and
#      `bench rig plant --can vcan0 --overrun warn` as two processes;
#   4. `bench run --b1 vcan0 --b2 vcan1` (tests/vcan_rig_run.rs: plant, gateway and
#      VDC in one thread).
# Under TCG absolute numbers are the emulator's; cyclictest's line is the anchor.
#
#   deploy/vcan-vm/run --bin "$CARGO_TARGET_DIR/debug/bench" --bin /usr/bin/cyclictest \
#     --script deploy/vcan-vm/plant-period.sh --env PERIODS="1000 5000" --env SECONDS_EACH=10
#
# Needs bench at /bin/bench (or $BENCH_BIN) and cyclictest in $PATH (optional).
# Prints one block per run on stdout: the plant's timing summary lines (wake-up latency,
# compute time, overruns / missed deadlines / skipped periods) and cyclictest's
# `cyclictest-us interval=.. n=.. p50=.. p99=.. max=.. overflows=..`.
set -u
bench="${BENCH_BIN:-/bin/bench}"
periods="${PERIODS:-1000 5000}"
secs="${SECONDS_EACH:-10}"

# The percentiles of a `cyclictest -q -h N` histogram (1 us buckets, one thread).
cyclictest_line() { # FILE INTERVAL_US
  # (busybox awk reads "000123" as octal: the zeros go first)
  awk -v iv="$2" '
    function num(s) { sub(/^0+/, "", s); return s + 0 }
    /^[0-9]/ { b[NR] = num($1); c[NR] = num($2); n += c[NR]; last = NR; next }
    /^# Max Latencies/ { max = num($4) }
    /^# Histogram Overflows/ { ov = num($4) }
    END {
      if (n == 0) { print "cyclictest-us interval=" iv " n=0"; exit }
      r50 = int((n * 50 + 99) / 100); r99 = int((n * 99 + 99) / 100)
      for (i = 1; i <= last; i++) {
        if (!(i in c)) continue
        seen += c[i]
        if (p50 == "" && seen >= r50) p50 = b[i]
        if (p99 == "" && seen >= r99) p99 = b[i]
      }
      if (p99 == "") p99 = ">" b[last]
      printf "cyclictest-us interval=%d n=%d p50=%s p99=%s max=%d overflows=%d\n", iv, n, p50, p99, max, ov
    }' "$1"
}

plant_lines() { # the plant's timing lines from bench's stdout
  grep -E '^(periods:|wake-up latency:|compute time:|overruns:|mode )' "$1"
}

for p in $periods; do
  echo "== period $p us, $secs s each (guest uptime $(cut -d' ' -f1 /proc/uptime) s)"

  echo "-- 1. bench rig plant --can vcan0 --period-us $p (skip policy, candump listening)"
  candump -L vcan0 >/tmp/pp-dump.log &
  dump=$!
  sleep 0.5
  "$bench" rig plant --can vcan0 --duration "$secs" --period-us "$p" --out "/tmp/pp-plant-$p" \
    >/tmp/pp-plant.txt 2>/tmp/pp-plant.err
  echo "exit $?"
  sleep 0.2
  kill "$dump"; wait "$dump" 2>/dev/null
  plant_lines /tmp/pp-plant.txt
  echo "candump frames: $(wc -l </tmp/pp-dump.log)"

  if command -v cyclictest >/dev/null; then
    echo "-- 2. cyclictest -m -i $p -t 1 -D $secs (SCHED_OTHER, as the plant)"
    cyclictest -m -i "$p" -t 1 -D "$secs" -q -h 20000 >/tmp/pp-cyc.txt 2>/tmp/pp-cyc.err
    cyclictest_line /tmp/pp-cyc.txt "$p"
  else
    echo "-- 2. no cyclictest in the guest (give --bin /usr/bin/cyclictest)"
  fi

  echo "-- 3. bench ecu vdc + bench rig plant --overrun warn --period-us $p (two processes)"
  "$bench" ecu vdc --can vcan0 --log /tmp/pp-vdc.csv >/tmp/pp-vdc.txt 2>&1 &
  vdc=$!
  sleep 0.5
  "$bench" rig plant --can vcan0 --period-us "$p" --overrun warn --out "/tmp/pp-ecu-$p" \
    >/tmp/pp-ecu.txt 2>/tmp/pp-ecu.err
  echo "exit $?"
  kill -INT "$vdc"; wait "$vdc" 2>/dev/null
  plant_lines /tmp/pp-ecu.txt
  # The VDC's longest gap between steps (10 ms apart): the tests' MAX_STEP_GAP_S.
  awk -F, 'NR > 1 { t = $1 + 0; if (NR > 2 && t - prev > gap) gap = t - prev; prev = t }
    END { printf "vdc longest step gap %.1f ms\n", gap * 1000 }' /tmp/pp-vdc.csv

  echo "-- 4. bench run --b1 vcan0 --b2 vcan1 --period-us $p"
  "$bench" run --b1 vcan0 --b2 vcan1 --period-us "$p" --out "/tmp/pp-run-$p" \
    >/tmp/pp-run.txt 2>/tmp/pp-run.err
  echo "exit $?"
  grep -E '^(bench run|VDC:)' /tmp/pp-run.txt
  # The plant's timing from summary.json (pretty-printed): the "timing" object, flattened.
  awk '/"timing": \{/ { on = 1; depth = 0 }
    on { line = $0; gsub(/[ ",]/, "", line)
      if (line !~ /^[][0-9]*$/ && line !~ /_buckets_ns/) printf "%s ", line
      depth += gsub(/\{/, "{"); depth -= gsub(/\}/, "}"); if (depth == 0) { on = 0; print "" } }' \
    "/tmp/pp-run-$p/summary.json"
done
