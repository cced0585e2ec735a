#!/usr/bin/env bash
# feed.sh PACE_BIN RT N OUTDIR [extra toml lines]: a supervisor, N goals back to back, smaps after each.
set -u
bin=$1; rt=$2; n=$3; out=$4; shift 4
mkdir -p "$out"
prefix="meas/$$"
cat > "$out/sup.toml" <<T
queue_capacity = 2
trace_dir = "$out/traces"
[episode]
time_scale = 0.02
rt = "$rt"
$*
T
echo "shm files before: $(ls /dev/shm | wc -l)" | tee "$out/log.txt"
"$bin" supervise --config "$out/sup.toml" --prefix "$prefix" 2> "$out/sup.err" &
pid=$!
for i in $(seq 50); do grep -q "serving goals" "$out/sup.err" && break; sleep 0.2; done
echo "start: $(python3 /work/ops-meas/smaps.py $pid)" | tee -a "$out/log.txt"
tasks=(0 1 2 3 4 5 6 7 8 9)
for i in $(seq 1 $n); do
  t=${tasks[$(( (i-1) % 10 ))]}
  "$bin" goal --prefix "$prefix" --task "$t" --seed 42 --wait > /dev/null 2>>"$out/goal.err"
  echo "goal $i rc=$? shm=$(ls /dev/shm | wc -l): $(python3 /work/ops-meas/smaps.py $pid)" | tee -a "$out/log.txt"
done
cp /proc/$pid/smaps "$out/smaps.end"
kill -TERM $pid; wait $pid
echo "shm files after exit: $(ls /dev/shm | wc -l)" | tee -a "$out/log.txt"
