#!/usr/bin/env bash
# All benchmarks, one core each: bash benchmarks/run.sh  (figures go to docs/performance.md)
set -euo pipefail
cd "$(dirname "$0")/.."
echo "## world step throughput"; taskset -c 0 python benchmarks/bench_world.py "$@"
echo; echo "## logging and report"; taskset -c 0 python benchmarks/bench_logging.py
