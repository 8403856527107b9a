#!/usr/bin/env bash
# The peer comparison of issue 7: the disk workload (N bidisperse disks, phi = 0.84, forward
# Euler, dt = 0.02, gdot = 1e-4) in LAMMPS and in shearsim, alternating, PAIRS times, printing
# particle-steps per second of each run, the medians and their ratio, and the median of the
# pairs' ratios (the machine's speed drifts over minutes; a pair runs within one stretch of it).
#
#   bash benches/peer/run.sh [N] [STEPS] [PAIRS]      (defaults 1024 100000 3)
#
# Installs LAMMPS into target/peer-venv from PyPI ('lammps[mpi]', see ../shared/spec/PEERS.md)
# on first use and builds shearsim in release mode.
#
# Both runs write the same output: LAMMPS prints energy and pressure every STEPS/10 steps (its
# thermo) and no restart file; shearsim samples its observables every STEPS/10 steps
# (output.every) and writes one checkpoint, at the end (checkpoint.every), and no trace. With
# shearsim's defaults (2000 samples a run, a checkpoint every 5% of it) its run of the default
# workload took 2% longer (median of 5 alternated pairs; README, Performance, 2026-12-21 noon).
set -euo pipefail
N=${1:-1024}
STEPS=${2:-100000}
PAIRS=${3:-3}
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
VENV="$ROOT/target/peer-venv"
LMP="$VENV/bin/lmp"
if [ ! -x "$LMP" ]; then
  echo "installing LAMMPS into $VENV (pip install 'lammps[mpi]')" >&2
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q 'lammps[mpi]'
fi
(cd "$ROOT" && cargo build --release -q -p shearsim)
SHEARSIM="$ROOT/target/release/shearsim"
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
cat > "$WORK/disks.toml" <<TOML
description = "peer workload: N = $N disks, phi = 0.84, Euler, dt = 0.02, gdot = 1e-4"
[particles]
n = $N
alpha = 0.0
phi = 0.84
[flow]
kind = "simple_shear"
rate = 1e-4
[run]
dt = 0.02
integrator = "euler"
seed = 1
steps = $STEPS
[output]
every = $(( STEPS / 10 > 0 ? STEPS / 10 : 1 ))
[checkpoint]
every = $STEPS
TOML
lammps_rate() {
  (cd "$WORK" && "$LMP" -in "$HERE/in.disks.lmp" -log none -screen "$WORK/lmp.out" \
    -var N "$N" -var phi 0.84 -var dt 0.02 -var gdot 1e-4 -var steps "$STEPS" -var seed 4711 \
    > /dev/null)
  # "Performance: ... tau/day, ... timesteps/s, X Matom-step/s"
  grep -o '[0-9.e+-]* Matom-step/s' "$WORK/lmp.out" | awk '{printf "%.6e\n", $1 * 1e6}'
}
shearsim_rate() {
  "$SHEARSIM" run "$WORK/disks.toml" --out "$WORK/run" --force --no-trace |
    grep -o '[0-9.e+-]* particle-steps/s' | awk '{printf "%.6e\n", $1}'
}
median() { sort -g | awk '{a[NR]=$1} END {print (NR%2) ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2}'; }
printf '%-6s %-10s %-18s %-18s %s\n' pair N "LAMMPS p-steps/s" "shearsim p-steps/s" ratio
: > "$WORK/l"; : > "$WORK/s"; : > "$WORK/r"
for k in $(seq 1 "$PAIRS"); do
  l=$(lammps_rate); s=$(shearsim_rate)
  r=$(awk -v a="$s" -v b="$l" 'BEGIN {print a / b}')
  echo "$l" >> "$WORK/l"; echo "$s" >> "$WORK/s"; echo "$r" >> "$WORK/r"
  printf '%-6s %-10s %-18s %-18s %.2f\n' "$k" "$N" "$l" "$s" "$r"
done
ml=$(median < "$WORK/l"); ms=$(median < "$WORK/s")
printf '%-6s %-10s %-18s %-18s %.2f\n' median "$N" "$ml" "$ms" "$(awk -v a="$ms" -v b="$ml" 'BEGIN {print a / b}')"
printf '%-6s %-10s %-18s %-18s %.2f\n' "pairs'" "$N" "" "median ratio:" "$(median < "$WORK/r")"
