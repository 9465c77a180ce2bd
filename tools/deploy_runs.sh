#!/usr/bin/env bash
# The runs of docs/results.md's "Deployment: other runtimes and int8", one at a time, one thread each:
#   tools/deploy_runs.sh   (from the repository root; the checkpoints as that section trains them)
# then: python tools/deploy_table.py $O/paper_norse $O/paper_rockpool $O/offsets_norse ...
set -u
cd "$(dirname "$0")/.."
export PYTHONPATH=$PWD OMP_NUM_THREADS=1
PY=${PY:-.venv/bin/python}
PAPER=${PAPER:-/tmp/deploy_paper_run/checkpoints/final.pt}
OFFSETS=${OFFSETS:-"multirun/task_family/bench/model=snn,seed=0,task=offsets/checkpoints/final.pt"}
PROTO=${PROTO:-/tmp/deploy_paperproto_run/checkpoints/final.pt}
O=${O:-/tmp/deploy_runs}
mkdir -p "$O"
for rt in norse rockpool; do
  $PY -m uav_snn_rl.cli.export_nir checkpoint=$PAPER out=$O/paper_$rt.nir form=$rt
  $PY -m uav_snn_rl.cli.export_nir checkpoint="$OFFSETS" out=$O/offsets_$rt.nir form=$rt
  $PY -m uav_snn_rl.cli.export_nir checkpoint=$PROTO out=$O/proto_$rt.nir form=$rt
done
for rt in norse rockpool; do
  ( time $PY -m uav_snn_rl.cli.evaluate policy=nir nir=$O/paper_$rt.nir nir_runtime=$rt checkpoint=$PAPER quantize=int8 threads=1 hydra.run.dir=$O/paper_$rt ) > $O/paper_$rt.log 2>&1
  ( time $PY -m uav_snn_rl.cli.evaluate policy=nir nir=$O/offsets_$rt.nir nir_runtime=$rt checkpoint="'$OFFSETS'" quantize=int8 threads=1 hydra.run.dir=$O/offsets_$rt ) > $O/offsets_$rt.log 2>&1
  ( time $PY -m uav_snn_rl.cli.evaluate policy=nir nir=$O/proto_$rt.nir nir_runtime=$rt checkpoint=$PROTO quantize=int8 threads=1 hydra.run.dir=$O/proto_$rt ) > $O/proto_$rt.log 2>&1
done
( time $PY -m uav_snn_rl.cli.evaluate checkpoint=$PAPER quantize=int8 baselines=false threads=1 progress=false hydra.run.dir=$O/paper_learned_int8 ) > $O/paper_learned_int8.log 2>&1
echo done > $O/DONE
