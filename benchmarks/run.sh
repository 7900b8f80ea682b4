#!/usr/bin/env bash
# All benchmarks, one core each: bash benchmarks/run.sh  (figures go to docs/performance.md)
set -euo pipefail
cd "$(dirname "$0")/.."
echo "## world step throughput"; taskset -c 0 python benchmarks/bench_world.py "$@"
echo; echo "## logging and report"; taskset -c 0 python benchmarks/bench_logging.py
echo; echo "## agent-side token pipeline"; taskset -c 0 python benchmarks/bench_agent.py
echo; echo "## WM-CDT: online latency, update time, parameters"; taskset -c 0 python benchmarks/bench_wmcdt.py
echo; echo "## WM-CDT: where one update's time goes, by section"; taskset -c 0 python benchmarks/bench_update_sections.py
echo; echo "## WM-CDT: matrix-product FLOPs per update and the floor of a 100k run"; taskset -c 0 python benchmarks/bench_flops.py
echo; echo "## every trained method: parameters, training ms/env step, latency (Table III)"; taskset -c 0 python benchmarks/bench_methods.py
echo; echo "## training throughput: env steps/s per method, and the ways to use 2 cores"; python benchmarks/bench_throughput.py
echo; echo "## stage-1 encoder pretraining (5e4 transitions, 2 cores)"
root=$(mktemp -d); /usr/bin/time -f "%e s wall" wmcdt pretrain-encoder runs_root="$root"
echo; echo "## command-line start-up: wmcdt --help, --cfg job"; python benchmarks/bench_cli.py
echo; echo "## torch threads: batch-1 acting and batch-128 training, as found and loaded"; python benchmarks/bench_threads.py
