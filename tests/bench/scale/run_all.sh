#!/bin/bash
# The study at 1x and 10x its sample (single integrator, every default controller) on a
# local Dask cluster of 2 workers and on the process pool: docs/cluster.md's table.
# Run from the repository with its venv active; writes LOG_DIR/*.log and one JSON line each.
set -e
HERE=$(cd "$(dirname "$0")" && pwd)
LOG_DIR=${LOG_DIR:-/tmp/cdfbench-scale}
mkdir -p "$LOG_DIR"
S="python -m cdfbench study --systems single_integrator --no-progress --jobs 2"
for run in "x1_dask --executor dask" "x10_dask --fields 500 --executor dask" \
           "x10_processes --fields 500 --executor processes" "x1_processes --executor processes"; do
    set -- $run
    name=$1; shift
    rm -rf "$LOG_DIR/out_$name"
    python "$HERE/measure.py" "$LOG_DIR/$name.log" $S "$@" --out "$LOG_DIR/out_$name"
done
python "$HERE/overhead.py"
