#!/usr/bin/env bash
# The CPU-budget grid's remaining cells, one part (about an hour or less) at a time, so that
# a machine that goes away loses at most the part it was running. Each finished part's
# results.json is copied to $PARTS_DIR/<part>.json; a part whose file is there is skipped, so
# running the script again resumes the queue. A failed part is logged and the queue goes on;
# at the end it lists the failed parts and exits non-zero if there were any.
#
# bash reads a script while it runs it, so run a copy: editing the checkout's file would
# change what the running queue does next.
#
#   git worktree add ../grid18 a82e472 && (cd ../grid18 && make install)
#   cp benchmarks/grid_cpu_parts.sh ../grid-queue.sh
#   GRID_WORKTREE=../grid18 OTPIPE_HOME=/work/grid18-home PARTS_DIR=/work/grid-parts \
#     PUBLISHED_DIR=docs/results/report-grid-cpu bash ../grid-queue.sh >> grid-queue.log 2>&1
#
# PUBLISHED_DIR (optional) holds the published parts' jsons: a part is skipped too when one of
# them has its dataset with all of its methods, so a new machine, whose PARTS_DIR is empty,
# does not run again what the report already holds.
#
# Publishing a part: copy its json to docs/results/report-grid-cpu/part-N.json, then
# `otpipe grid-report docs/results/report-grid-cpu/part-*.json --out docs/results/report-grid-cpu
# --config conf/grid-cpu.yaml --readme README.md`.
set -u
GRID_WORKTREE=$(cd "${GRID_WORKTREE:?the checkout at the grid commit}" && pwd)
export OTPIPE_HOME=${OTPIPE_HOME:?a home of its own for the grid}
export PREFECT_HOME=$OTPIPE_HOME/prefect
export PREFECT_SERVER_ANALYTICS_ENABLED=false
PARTS_DIR=${PARTS_DIR:?where finished parts go}
if [ -n "${PUBLISHED_DIR-}" ]; then  # resolved before the cd below
  PUBLISHED_DIR=$(cd "$PUBLISHED_DIR" && pwd) || exit 1
fi
mkdir -p "$OTPIPE_HOME" "$PARTS_DIR"
cd "$GRID_WORKTREE" || exit 1
FAILED=()

published() {  # dataset methods: returns 0 if published, 1 if not, 2 on a json it cannot read
  [ -n "${PUBLISHED_DIR-}" ] || return 1
  python3 - "$PUBLISHED_DIR" "$1" "$2" <<'EOF'
import json
import sys
from pathlib import Path

folder, dataset, methods = Path(sys.argv[1]), sys.argv[2], {m.strip() for m in sys.argv[3].split(",")}
held = []  # every file read before any answer: one it cannot read leaves the answer unknown
for part in sorted(folder.glob("part-*.json")):
    try:
        held += [(cell["dataset"], set(cell["methods"])) for cell in json.loads(part.read_text())["cells"]]
    except (OSError, ValueError, KeyError, TypeError) as error:
        sys.exit(f"{part}: not a grid part's results.json ({error!r})")  # exit status 1
sys.exit(0 if any(name == dataset and methods <= had for name, had in held) else 3)
EOF
  case $? in 0) return 0 ;; 3) return 1 ;; *) return 2 ;; esac
}

run_part() {  # name dataset methods
  local name=$1 dataset=$2 methods=$3 out=$PARTS_DIR/$1.json marker newest rc
  [ -e "$out" ] && { echo "$(date -u +%FT%TZ) skip $name (done)"; return; }
  published "$dataset" "$methods"
  case $? in
    0) echo "$(date -u +%FT%TZ) skip $name (published)"; return ;;
    2) echo "$(date -u +%FT%TZ) FAILED $name: cannot tell whether $PUBLISHED_DIR has it"
       FAILED+=("$name"); return ;;
  esac
  marker=$(mktemp)
  echo "$(date -u +%FT%TZ) start $name: $dataset [$methods]"
  .venv/bin/otpipe grid conf/grid-cpu.yaml --set "only=[$dataset]" \
    --set include_optional=true --set "only_methods=[$methods]"
  rc=$?
  if [ "$rc" -eq 0 ]; then
    newest=$(find "$OTPIPE_HOME/reports/report-grid-cpu" -name results.json -newer "$marker" \
      -printf '%T@ %p\n' | sort -n | tail -1 | cut -d' ' -f2-)
    if [ -n "$newest" ]; then
      cp "$newest" "$out.tmp" && mv "$out.tmp" "$out"
      echo "$(date -u +%FT%TZ) done $name -> $out"
    else
      echo "$(date -u +%FT%TZ) FAILED $name: no new results.json"
      FAILED+=("$name")
    fi
  else
    echo "$(date -u +%FT%TZ) FAILED $name (exit $rc)"
    FAILED+=("$name")
  fi
  rm -f "$marker"
}

# halfcheetah-medium's last cells ran as parts 24 and 25 (published in docs/results/).
for ds in walker2d-medium-expert halfcheetah-medium-expert; do
  run_part "$ds-a1" "$ds" "iql+true, iql+ot"
  run_part "$ds-a2" "$ds" "td3bc+true, td3bc+ot"
  run_part "$ds-b1" "$ds" "iql+ot@10demos, iql+ot@10demos-a1b1"
  # An optional part: BC on all of walker2d-medium-expert and on its best tenth, what IQL's
  # actor comes to where the OT labels are nearly a constant (there its OT seeds fell).
  if [ "$ds" = walker2d-medium-expert ]; then
    run_part "$ds-d" "$ds" "bc10+none@all, bc10+none"
  fi
  run_part "$ds-b2" "$ds" "iql+oril, td3bc+ot@centred"
  run_part "$ds-c" "$ds" "demodice+none"
done
if [ ${#FAILED[@]} -gt 0 ]; then
  echo "$(date -u +%FT%TZ) queue finished; FAILED: ${FAILED[*]} (run the script again to retry them)"
  exit 1
fi
echo "$(date -u +%FT%TZ) queue finished"
