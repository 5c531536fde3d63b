#!/usr/bin/env bash
# Alternating rounds on one set of files: the inspection of an older checkout and of this one, every output and
# --no-csv, then CloudCompare's -C2M_DIST on the same two files (the machine's speed swings from minute to
# minute, so only runs side by side compare). Wall seconds, one line a run.
#
#   bench/scale_rounds.sh OLD_CHECKOUT SCAN.ply CAD.stl [ROUNDS]
#
# OLD_CHECKOUT: e.g. `git worktree add /tmp/old <rev>` (run `python -m scanqc.registration.kernels.cache` there once).
# SCAN/CAD: e.g. the files bench/scale.py writes (make_files), in the CAD's frame.
set -euo pipefail
old=$1; scan=$2; cad=$3; rounds=${4:-2}
here=$(cd "$(dirname "$0")/.." && pwd)
py="$here/.venv/bin/python"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp "$scan" "$work/scan.ply"; cp "$cad" "$work/cad.stl"
for _ in $(seq "$rounds"); do
  for args in "" "--no-csv"; do
    for tree in "$old" "$here"; do
      rm -rf "$work/out" && mkdir "$work/out"
      /usr/bin/time -f "%e" -o "$work/t" "$py" -c "
import sys; sys.path.insert(0, '$tree')
sys.argv = ['scanqc', 'inspect', '$work/scan.ply', '$work/cad.stl', '--tolerance', '0.1', '--out', '$work/out', '--json'] + sys.argv[1:]
from scanqc.app.cli import main; main()" $args > /dev/null 2>&1
      echo "$tree ${args:-every-output} $(cat "$work/t") s"
    done
  done
  rm -f "$work"/*C2M_DIST*
  (cd "$work" && QT_QPA_PLATFORM=offscreen /usr/bin/time -f "%e" -o "$work/t" CloudCompare -SILENT -AUTO_SAVE OFF \
     -C_EXPORT_FMT PLY -O scan.ply -O cad.stl -C2M_DIST -SAVE_CLOUDS > /dev/null 2>&1)
  echo "CloudCompare $(cat "$work/t") s"
done
