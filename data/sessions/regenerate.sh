#!/usr/bin/env bash
# Re-records the five golden sessions (data/README.md says what each one is).
# Run from the repository root after `cargo build --release`; a change that
# alters what the simulator measures or how a session is written is accepted
# by running this and committing the result.
set -euo pipefail
g=./target/release/gonio
d=data/sessions
plan=$d/small-plan.toml
for s in clean faulty-wire faulty-resumed tcp pty; do rm -rf "${d:?}/$s"; done

$g sweep --config $plan --sim-config $d/clean-sim.toml --out $d/clean >/dev/null 2>&1
$g sweep --config $plan --sim-config $d/faulty-sim.toml --out $d/faulty-wire >/dev/null 2>&1

# Killed with SIGKILL once 15 rows are on disk, then resumed.
$g sweep --config $plan --sim-config $d/faulty-sim.toml --out $d/faulty-resumed >/dev/null 2>&1 &
pid=$!
rows() { local n; n=$(grep -vc '^#\|^seq' "$d/faulty-resumed/measurements.csv" 2>/dev/null) || true; echo "${n:-0}"; }
until [ "$(rows)" -ge 15 ]; do sleep 0.001; done
kill -9 $pid; wait $pid 2>/dev/null || true
$g sweep --resume $d/faulty-resumed --sim-config $d/faulty-sim.toml >/dev/null 2>&1

# Real time over TCP, every wire fault at 2 %.
$g sim --tcp 127.0.0.1:5029 --config $d/faulty-sim.toml >/dev/null 2>&1 &
sim=$!
sleep 1
$g sweep --config $plan --tcp 127.0.0.1:5029 --out $d/tcp >/dev/null 2>&1
kill $sim; wait $sim 2>/dev/null || true

# Real time over a pseudo-terminal, no faults.
log=$(mktemp)
$g sim --pty --config $d/clean-sim.toml >"$log" 2>&1 &
sim=$!
until grep -q /dev/pts "$log"; do sleep 0.1; done
port=$(grep -o '/dev/pts/[0-9]*' "$log" | head -1)
$g sweep --config $plan --port "$port" --out $d/pty >/dev/null 2>&1
kill $sim; wait $sim 2>/dev/null || true
rm -f "$log"
for s in clean faulty-wire faulty-resumed tcp pty; do
    echo "$s: $(grep -c '' $d/$s/measurements.csv) lines, $(grep -c '^\[\[runs\]\]' $d/$s/manifest.toml) run(s)"
done
