# Shared by the benchmark scripts that time another engine (lammps-dem.sh,
# liggghts-wet.sh); sourced. Set ENGINE (the "code" printed) before use.

# The launcher prefix for R MPI ranks (empty for one); Open MPI refuses root
# and more ranks than cores unless told.
mpi_launcher() {
  local r=$1
  if [[ $r -le 1 ]]; then return; fi
  if ! command -v mpirun >/dev/null 2>&1; then
    echo "$ENGINE: mpirun not found, cannot run $r ranks" >&2; exit 1
  fi
  if mpirun --version 2>&1 | grep -q "Open MPI"; then
    echo "mpirun -np $r --allow-run-as-root --oversubscribe"
  else
    echo "mpirun -np $r"
  fi
}

# Reads the last "Loop time of X on P procs for N steps with M atoms" line of
# the engine's output FILE (the timed run) into loop_wall, loop_procs,
# loop_steps and loop_atoms, and prints the run's JSON line.
report_loop_time() {
  local line
  line=$(grep '^Loop time of' "$1" | tail -n 1)
  read -r loop_wall loop_procs loop_steps loop_atoms < <(awk '{print $4, $6, $9, $12}' <<<"$line")
  awk -v c="$ENGINE" -v w="$loop_wall" -v p="$loop_procs" -v n="$loop_steps" -v m="$loop_atoms" 'BEGIN {
    printf "{\"code\": \"%s\", \"ranks\": %d, \"particles\": %d, \"steps\": %d, \"wall_s\": %.6g, \"particle_steps_per_s\": %.6g}\n", c, p, m, n, w, m * n / w }'
}

# The median line of the runs whose wall times follow (after the last
# report_loop_time, whose ranks, steps and atoms it repeats).
report_median() {
  local median
  median=$(printf '%s\n' "$@" | sort -g | awk '{a[NR] = $1} END {print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2}')
  awk -v c="$ENGINE" -v w="$median" -v p="$loop_procs" -v n="$loop_steps" -v m="$loop_atoms" -v k="$#" 'BEGIN {
    printf "{\"code\": \"%s\", \"ranks\": %d, \"particles\": %d, \"steps\": %d, \"wall_s\": %.6g, \"particle_steps_per_s\": %.6g, \"stat\": \"median\", \"repeat\": %d}\n", c, p, m, n, w, m * n / w, k }'
}
