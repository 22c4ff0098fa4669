#!/bin/bash
# A biris sweep on a Slurm allocation: a Ray head on the first node, a Ray worker on every
# other node, and the sweep's driver (the only writer of the store) beside the head. The
# driver starts no job once the allocation has less than one job's duration left
# (--stop-after), so every job it starts is recorded before the allocation ends; the same
# command in the next allocation skips what is done and resumes the rest from their
# checkpoints.
#
#   sbatch --nodes=4 --time=24:00:00 scripts/slurm/biris_ray.sbatch sweeps/table2.toml
#   sbatch --nodes=2 --gpus-per-node=4 scripts/slurm/biris_ray.sbatch sweeps/table2.toml \
#       --set seed_group=10 --gpus-per-job 0.5
#
# Settings, from the environment sbatch passes on (all optional):
#   BIRIS_STORE        the SQLite store, written by the driver alone (default out/biris.db
#                      in the folder sbatch ran in)
#   BIRIS_CKPT_ROOT    where jobs keep checkpoints, reachable from every node: a shared
#                      folder or a URI such as s3://bucket/ckpt (default: BIRIS_STORE's
#                      folder .checkpoints beside it, which must then be shared)
#   BIRIS_JOB_MINUTES  one job's duration in minutes, kept free before the time limit
#                      (default 180; `biris sweep FILE --dry-run` estimates it)
#   BIRIS_VENV         a virtual environment to activate (biris with its ray extra)
#   RAY_PORT           the head's port (default 6379)
# Further arguments go to `biris sweep` (--cpus-per-job 1, --gpus-per-job 0.25, --set ...).
#
#SBATCH --job-name=biris-sweep
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --exclusive
#SBATCH --time=24:00:00
#SBATCH --output=biris-sweep-%j.out

set -euo pipefail

minutes_left() { # squeue's %L: [D-]HH:MM:SS or MM:SS; anything else (UNLIMITED): no limit
  local t=$1 d=0 h=0 m=0 parts
  if [[ $t == *-* ]]; then
    d=${t%%-*}
    t=${t#*-}
  fi
  IFS=: read -r -a parts <<<"$t"
  case ${#parts[@]} in
    3) h=${parts[0]} m=${parts[1]} ;;
    2) m=${parts[0]} ;;
    *)
      echo 1000000
      return
      ;;
  esac
  echo $((10#$d * 1440 + 10#$h * 60 + 10#$m))
}

main() {
  local sweep_file=${1:?usage: sbatch biris_ray.sbatch SWEEP_FILE [biris sweep options]}
  shift
  cd "${SLURM_SUBMIT_DIR:-.}"
  if [[ -n ${BIRIS_VENV:-} ]]; then
    # shellcheck disable=SC1091
    source "$BIRIS_VENV/bin/activate"
  fi
  local store=${BIRIS_STORE:-out/biris.db}
  local ckpt_root=${BIRIS_CKPT_ROOT:-$store.checkpoints}
  local job_minutes=${BIRIS_JOB_MINUTES:-180}
  local port=${RAY_PORT:-6379}
  mkdir -p "$(dirname "$store")"

  # Ray checks a token on every connection: only processes that hold it join or drive
  # this cluster. The file is this user's alone, in the (shared) submit folder.
  token_dir=$(mktemp -d "$PWD/.ray-token-${SLURM_JOB_ID}.XXXX")
  chmod 700 "$token_dir"
  (umask 077 && python -c "import secrets; print(secrets.token_hex(32))" >"$token_dir/token")
  export RAY_AUTH_MODE=token RAY_AUTH_TOKEN_PATH="$token_dir/token"

  mapfile -t nodes < <(scontrol show hostnames "$SLURM_JOB_NODELIST")
  local head_node=${nodes[0]}
  local head_ip
  head_ip=$(srun --nodes=1 --ntasks=1 -w "$head_node" hostname --ip-address | awk '{print $1}')
  local address="$head_ip:$port"
  local cpus=${SLURM_CPUS_ON_NODE:-$(nproc)}
  trap cleanup EXIT

  # the head listens on the allocation's address; no dashboard
  srun --nodes=1 --ntasks=1 -w "$head_node" --overlap \
    ray start --head --node-ip-address="$head_ip" --port="$port" --num-cpus="$cpus" \
    --include-dashboard=false --block &
  sleep 10
  local node
  for node in "${nodes[@]:1}"; do
    srun --nodes=1 --ntasks=1 -w "$node" --overlap \
      ray start --address="$address" --num-cpus="$cpus" --block &
  done
  python - "$address" "${#nodes[@]}" <<'EOF'
import sys, time

import ray

ray.init(address=sys.argv[1], log_to_driver=False)
deadline = time.monotonic() + 300
while sum(n["Alive"] for n in ray.nodes()) < int(sys.argv[2]):
    if time.monotonic() > deadline:
        sys.exit("not every node joined the Ray cluster within 5 minutes")
    time.sleep(2)
EOF

  # start no job later than one job's duration (and 5 minutes to stop) before the end
  local left stop_after
  left=$(minutes_left "$(squeue -h -j "$SLURM_JOB_ID" -o %L)")
  stop_after=$((left - job_minutes - 5))
  if ((stop_after < 1)); then
    echo "the allocation has $left minutes left: less than one job" \
      "(BIRIS_JOB_MINUTES=$job_minutes) and 5 minutes" >&2
    exit 2
  fi
  biris sweep "$sweep_file" --backend ray --address "$address" --store "$store" \
    --checkpoint-root "$ckpt_root" --stop-after "$stop_after" --no-progress "$@"
}

cleanup() {
  srun --nodes="${#nodes[@]}" --ntasks-per-node=1 --overlap ray stop --force \
    >/dev/null 2>&1 || true
  rm -rf "$token_dir"
}

if [[ ${BASH_SOURCE[0]} == "$0" ]]; then
  main "$@"
fi
